-- dfr catalog, version 3: class-level trends of mining runs, indexed for the analysts' queries
-- ("which pairs peak at t = 6 during lift?"). Object-level summaries are Parquet
-- (runs/<id>/summaries.parquet): a row per (object, pair) does not fit SQLite at scale.

CREATE TABLE IF NOT EXISTS class_trends (
    run_id      INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    class       TEXT    NOT NULL,
    a           TEXT    NOT NULL,
    b           TEXT    NOT NULL,
    peak_t      INTEGER,              -- argmax_t |mean dFr_t| (1-based), null if no value
    peak_value  REAL,                 -- the mean trend's value there
    support     REAL    NOT NULL,     -- share of the class's objects peaking at peak_t
    objects     INTEGER NOT NULL,
    mean_trend  TEXT    NOT NULL,     -- JSON array: the mean dFr at t = 1 … T-1 (null: no value)
    PRIMARY KEY (run_id, class, a, b)
);

CREATE INDEX IF NOT EXISTS class_trends_by_peak ON class_trends (run_id, peak_t, class);
CREATE INDEX IF NOT EXISTS class_trends_by_pair ON class_trends (run_id, a, b);
