-- dfr catalog, version 6: the objects table stored as one b-tree keyed by its primary key
-- (dataset_id, position), WITHOUT ROWID, and without the two indexes only inserts paid for.
-- Documented in docs/catalog.md ("objects").
--
-- Version 1's table kept four b-trees for every object row: the rowid table, the primary key
-- (dataset_id, position), UNIQUE (dataset_id, object_id) and objects_by_label (dataset_id,
-- label). Keeping them was most of an import's catalog time (100,000 objects: ~300 ms of
-- SQLite, against ~110 ms for the key alone, rows inserted in key order). No query of dfr's
-- uses the other two: a dataset's objects are read by position (the key), its class counts
-- group the dataset's rows (a sort of its own rows, by label), and a dataset is deleted by
-- the key's first column. Object ids stay unique within a dataset: every import checks it
-- before it writes anything (the importers' own checks, then the store's tally of the rows
-- it inserts), so the constraint's index only repeated that check. The columns, their
-- types, the CHECK on split and the cascade from datasets are the same.

CREATE TABLE objects_v6 (
    dataset_id  INTEGER NOT NULL REFERENCES datasets (id) ON DELETE CASCADE,
    position    INTEGER NOT NULL,            -- 0-based order in the dataset file
    object_id   TEXT    NOT NULL,            -- unique per dataset (checked by every import)
    label       TEXT    NOT NULL,
    split       TEXT    CHECK (split IN ('train', 'test')),
    length      INTEGER NOT NULL,            -- number of readings L
    PRIMARY KEY (dataset_id, position)
) WITHOUT ROWID;

INSERT INTO objects_v6 (dataset_id, position, object_id, label, split, length)
    SELECT dataset_id, position, object_id, label, split, length FROM objects
    ORDER BY dataset_id, position;

-- Dropping the old table drops its indexes (the primary key's, the unique one and
-- objects_by_label) with it.
DROP TABLE objects;

ALTER TABLE objects_v6 RENAME TO objects;
