-- ropetrick job queue, version 1. Never edit once released: add a new numbered file instead.
-- Times are unix seconds (REAL). States: queued -> running -> succeeded | failed | cancelled.

CREATE TABLE jobs (
    id               INTEGER PRIMARY KEY,
    state            TEXT    NOT NULL DEFAULT 'queued'
                     CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    spec             TEXT    NOT NULL,                      -- normalised JobSpec, JSON
    spec_version     INTEGER NOT NULL,
    priority         INTEGER NOT NULL DEFAULT 0,            -- higher runs first
    run_at           REAL    NOT NULL DEFAULT (unixepoch('subsec')),
    attempts         INTEGER NOT NULL DEFAULT 0,            -- claims so far (= current attempt)
    max_attempts     INTEGER NOT NULL DEFAULT 3 CHECK (max_attempts >= 1),
    worker_id        TEXT,
    lease_until      REAL,
    heartbeat_at     REAL,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    progress_episode  INTEGER,
    progress_episodes INTEGER,
    best_reward      REAL,
    idempotency_key  TEXT UNIQUE,
    error            TEXT,
    created_at       REAL    NOT NULL DEFAULT (unixepoch('subsec')),
    started_at       REAL,
    finished_at      REAL
);
CREATE INDEX jobs_claim ON jobs (state, priority DESC, run_at, id);
CREATE INDEX jobs_lease ON jobs (state, lease_until);

-- Progress and state events, tailed by the server for SSE (id = SSE event id).
CREATE TABLE job_events (
    id         INTEGER PRIMARY KEY,
    job_id     INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    attempt    INTEGER NOT NULL,
    kind       TEXT    NOT NULL CHECK (kind IN ('state', 'progress')),
    payload    TEXT    NOT NULL,                            -- JSON object
    created_at REAL    NOT NULL DEFAULT (unixepoch('subsec'))
);
CREATE INDEX job_events_tail ON job_events (job_id, id);

-- Files a job attempt produced, under <data-dir>/artifacts/<job>/<attempt>/; rows written last.
CREATE TABLE artifacts (
    id         INTEGER PRIMARY KEY,
    job_id     INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    attempt    INTEGER NOT NULL,
    kind       TEXT    NOT NULL,
    path       TEXT    NOT NULL,                            -- relative to the data directory
    created_at REAL    NOT NULL DEFAULT (unixepoch('subsec')),
    UNIQUE (job_id, attempt, kind)
);
CREATE INDEX artifacts_job ON artifacts (job_id, kind, id);

-- Every state change (and every new attempt) becomes a 'state' event in the same transaction,
-- whatever statement made it, so the SSE stream can never miss one.
CREATE TRIGGER jobs_state_event_insert AFTER INSERT ON jobs
BEGIN
    INSERT INTO job_events (job_id, attempt, kind, payload)
    VALUES (NEW.id, NEW.attempts, 'state',
            json_object('state', NEW.state, 'attempt', NEW.attempts, 'error', NEW.error));
END;

CREATE TRIGGER jobs_state_event_update AFTER UPDATE OF state, attempts ON jobs
WHEN NEW.state IS NOT OLD.state OR NEW.attempts IS NOT OLD.attempts
BEGIN
    INSERT INTO job_events (job_id, attempt, kind, payload)
    VALUES (NEW.id, NEW.attempts, 'state',
            json_object('state', NEW.state, 'attempt', NEW.attempts, 'error', NEW.error));
END;
