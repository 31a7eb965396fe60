-- dfr catalog, version 5: the SHA-256 and size of every file a run keeps in its folder
-- (runs/<id>/trends.parquet, output.parquet, summaries.parquet), recorded when the run is
-- recorded done (and when its summaries are built later), so that reading a run's files can
-- check their size and `dfr doctor` their SHA-256. Documented in docs/catalog.md.

CREATE TABLE IF NOT EXISTS run_files (
    run_id  INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    file    TEXT    NOT NULL,            -- relative to the workspace: runs/<id>/<name>
    sha256  TEXT    NOT NULL,            -- SHA-256 of the file's bytes
    bytes   INTEGER NOT NULL,            -- its size
    PRIMARY KEY (run_id, file)
);
