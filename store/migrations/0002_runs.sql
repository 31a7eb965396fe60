-- dfr catalog, version 2: runs (what ran, on what, with which plugins, how it ended) and their
-- metrics. Documented in docs/catalog.md.

CREATE TABLE IF NOT EXISTS runs (
    id            INTEGER PRIMARY KEY,
    kind          TEXT    NOT NULL,          -- mine, pipeline, experiment
    dataset       TEXT    NOT NULL,          -- the dataset's name when the run started
    dataset_hash  TEXT    NOT NULL,          -- its content hash: what exactly was mined
    parameters    TEXT    NOT NULL,          -- JSON: the resolved parameters of every stage
    plugins       TEXT    NOT NULL,          -- JSON: [{name, version, path, sha256}]
    pipeline      TEXT,                      -- the pipeline's text, for `dfr run`
    seed          INTEGER,
    status        TEXT    NOT NULL CHECK (status IN ('running', 'done', 'failed')),
    error         TEXT,                      -- why it failed
    timings       TEXT,                      -- JSON: seconds per stage
    outputs       TEXT,                      -- JSON: counts and files written
    started_at    TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at   TEXT
);

CREATE INDEX IF NOT EXISTS runs_by_dataset ON runs (dataset, started_at);

CREATE TABLE IF NOT EXISTS run_metrics (
    run_id  INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    name    TEXT    NOT NULL,
    value   REAL    NOT NULL,
    PRIMARY KEY (run_id, name)
);
