-- dfr catalog, version 1: datasets, their sensors and their objects.
-- Documented in docs/catalog.md. Later versions only add tables and columns.

CREATE TABLE IF NOT EXISTS datasets (
    id            INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL UNIQUE,
    content_hash  TEXT    NOT NULL,          -- SHA-256 of the canonical content (format-independent)
    file          TEXT    NOT NULL UNIQUE,   -- the Parquet file, relative to the workspace
    file_sha256   TEXT    NOT NULL,          -- SHA-256 of that file's bytes
    file_bytes    INTEGER NOT NULL,
    origin        TEXT    NOT NULL,          -- where the data came from (file path, simulator seed)
    format        TEXT    NOT NULL,          -- csv, parquet, ts, arff, simulator
    objects       INTEGER NOT NULL,
    sensors       INTEGER NOT NULL,
    classes       INTEGER NOT NULL,
    readings      INTEGER NOT NULL,          -- rows of the panel: sum of the objects' lengths
    min_length    INTEGER NOT NULL,
    max_length    INTEGER NOT NULL,
    imported_at   TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE IF NOT EXISTS sensors (
    dataset_id  INTEGER NOT NULL REFERENCES datasets (id) ON DELETE CASCADE,
    position    INTEGER NOT NULL,            -- 0-based column order, the order pairs use
    name        TEXT    NOT NULL,
    kind        TEXT    NOT NULL CHECK (kind IN ('continuous', 'discrete')),
    states      TEXT,                        -- discrete: JSON array of states in their order
    PRIMARY KEY (dataset_id, position),
    UNIQUE (dataset_id, name)
);

CREATE TABLE IF NOT EXISTS objects (
    dataset_id  INTEGER NOT NULL REFERENCES datasets (id) ON DELETE CASCADE,
    position    INTEGER NOT NULL,            -- 0-based order in the dataset file
    object_id   TEXT    NOT NULL,
    label       TEXT    NOT NULL,
    split       TEXT    CHECK (split IN ('train', 'test')),
    length      INTEGER NOT NULL,            -- number of readings L
    PRIMARY KEY (dataset_id, position),
    UNIQUE (dataset_id, object_id)
);

CREATE INDEX IF NOT EXISTS objects_by_label ON objects (dataset_id, label);
