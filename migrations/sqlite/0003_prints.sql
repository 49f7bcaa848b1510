-- Traces of physical prints uploaded to a finished job, each compared with the target and the
-- simulated deposit when it was stored (the comparison is kept as it was computed).
CREATE TABLE prints (
    id         INTEGER PRIMARY KEY,
    job_id     INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    label      TEXT,
    comparison TEXT    NOT NULL,                            -- JSON object
    created_at REAL    NOT NULL DEFAULT (unixepoch('subsec'))
);
CREATE INDEX prints_job ON prints (job_id, id);
