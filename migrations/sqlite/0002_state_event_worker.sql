-- State events also name the worker (who claimed, or who held the job when it changed state),
-- so a claim can be traced to one worker from the event stream alone.
DROP TRIGGER jobs_state_event_update;
CREATE TRIGGER jobs_state_event_update AFTER UPDATE OF state, attempts ON jobs
WHEN NEW.state IS NOT OLD.state OR NEW.attempts IS NOT OLD.attempts
BEGIN
    INSERT INTO job_events (job_id, attempt, kind, payload)
    VALUES (NEW.id, NEW.attempts, 'state',
            json_object('state', NEW.state, 'attempt', NEW.attempts, 'error', NEW.error,
                        'worker_id', COALESCE(NEW.worker_id, OLD.worker_id)));
END;
