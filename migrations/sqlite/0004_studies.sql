-- Studies: one base spec, one varied field, one child job per value (the jobs stay ordinary
-- jobs, claimed and run like any other). Cancelling a study cancels its unfinished children.
CREATE TABLE studies (
    id               INTEGER PRIMARY KEY,
    name             TEXT,
    field            TEXT    NOT NULL,                      -- dotted path in the job spec
    spec             TEXT    NOT NULL,                      -- the normalised base spec, JSON
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    idempotency_key  TEXT UNIQUE,
    created_at       REAL    NOT NULL DEFAULT (unixepoch('subsec'))
);

CREATE TABLE study_jobs (
    study_id INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    position INTEGER NOT NULL,                              -- 0-based, the order of the values
    value    TEXT    NOT NULL,                              -- the field's value, JSON
    job_id   INTEGER NOT NULL UNIQUE REFERENCES jobs (id) ON DELETE CASCADE,
    PRIMARY KEY (study_id, position)
);
