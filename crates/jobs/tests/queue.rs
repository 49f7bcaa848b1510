//! Queue behaviour on real databases, every test on both backends (a SQLite file and a
//! PostgreSQL schema, `support::TestDb`): lifecycle, fencing, lease expiry, cancel, artifacts,
//! pagination, and concurrent claims from several tasks and several OS processes.

#[macro_use]
mod support;

use std::collections::{HashMap, HashSet};
use std::process::Command;
use std::time::Duration;

use jobs::{
    ArtifactKind, DatabaseUrl, EnqueueOptions, EventKind, JobSpec, JobState, ListQuery, Progress,
    Queue, QueueError, QueueOptions, TargetSpec,
};
use serde_json::json;
use support::TestDb;

fn spec(tag: u64) -> JobSpec {
    let mut s = JobSpec::new(TargetSpec::Preset {
        preset: "line".into(),
        options: Default::default(),
    });
    s.training.seed = tag;
    s
}

async fn a_job_runs_through_its_states_and_emits_events(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    assert!(e.created);
    let rec = q.get(e.id).await.unwrap().unwrap();
    assert_eq!(rec.state, JobState::Queued);
    // The stored spec is the normalised one.
    assert_eq!(rec.spec["fluid"]["viscosity_pa_s"], 97.0);

    let job = q.claim("w1").await.unwrap().expect("a job");
    assert_eq!((job.id, job.attempt), (e.id, 1));
    assert_eq!(job.spec.training.seed, 1);
    assert!(q.claim("w2").await.unwrap().is_none(), "only one job");
    let lease = job.lease();
    assert!(!q.heartbeat(&lease).await.unwrap().cancel_requested);
    let (ev, hb) = q
        .progress(
            &lease,
            &Progress {
                episode: 1,
                episodes: 10,
                best_reward: Some(-0.5),
                payload: json!({"episode_return": -0.5}),
            },
        )
        .await
        .unwrap();
    assert!(ev > 0 && !hb.cancel_requested);
    q.finish_succeeded(&lease).await.unwrap();
    let rec = q.get(e.id).await.unwrap().unwrap();
    assert_eq!(rec.state, JobState::Succeeded);
    assert_eq!(rec.progress.as_ref().unwrap().episode, 1);
    assert_eq!(rec.progress.as_ref().unwrap().best_reward, Some(-0.5));
    assert!(rec.finished_at.is_some() && rec.started_at.is_some());

    let events = q.events_after(e.id, 0, 100).await.unwrap();
    let kinds: Vec<(EventKind, String)> = events
        .iter()
        .map(|ev| {
            (
                ev.kind,
                ev.payload
                    .get("state")
                    .and_then(|s| s.as_str())
                    .unwrap_or("")
                    .to_string(),
            )
        })
        .collect();
    assert_eq!(
        kinds,
        vec![
            (EventKind::State, "queued".into()),
            (EventKind::State, "running".into()),
            (EventKind::Progress, "".into()),
            (EventKind::State, "succeeded".into()),
        ]
    );
    assert_eq!(
        events[1].payload["worker_id"], "w1",
        "a claim names its worker"
    );
    assert_eq!(events[1].attempt, 1);
    assert_eq!(events[2].payload["episode_return"], -0.5);
    assert_eq!(events[2].payload["episodes"], 10);
    // Resuming after an id returns only the later events.
    let tail = q.events_after(e.id, events[1].id, 100).await.unwrap();
    assert_eq!(tail.len(), 2);
    // Writes after the end are fenced off.
    assert!(matches!(
        q.heartbeat(&lease).await,
        Err(QueueError::LeaseLost { .. })
    ));
}

async fn priority_then_age_orders_claims(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let low = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let high = q
        .enqueue(
            spec(2),
            EnqueueOptions {
                priority: 5,
                ..Default::default()
            },
        )
        .await
        .unwrap();
    let low2 = q.enqueue(spec(3), EnqueueOptions::default()).await.unwrap();
    let order: Vec<i64> = [
        q.claim("w").await.unwrap().unwrap().id,
        q.claim("w").await.unwrap().unwrap().id,
        q.claim("w").await.unwrap().unwrap().id,
    ]
    .into();
    assert_eq!(order, vec![high.id, low.id, low2.id]);
}

async fn idempotency_key_returns_the_first_job_and_refuses_a_different_spec(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let opts = EnqueueOptions {
        idempotency_key: Some("abc".into()),
        ..Default::default()
    };
    let a = q.enqueue(spec(1), opts.clone()).await.unwrap();
    let b = q.enqueue(spec(1), opts.clone()).await.unwrap();
    assert!(a.created && !b.created);
    assert_eq!(a.id, b.id);
    let err = q.enqueue(spec(2), opts).await.unwrap_err();
    assert!(
        matches!(err, QueueError::IdempotencyConflict { existing_id, .. } if existing_id == a.id)
    );
    assert_eq!(
        q.list(&ListQuery {
            limit: 10,
            ..Default::default()
        })
        .await
        .unwrap()
        .len(),
        1
    );
}

async fn an_invalid_spec_is_not_stored(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let mut s = spec(1);
    s.nozzle.height_m = -1.0;
    let err = q.enqueue(s, EnqueueOptions::default()).await.unwrap_err();
    assert!(
        matches!(&err, QueueError::Spec(e) if e.field == "nozzle.height_m"),
        "{err}"
    );
    assert!(
        q.list(&ListQuery {
            limit: 10,
            ..Default::default()
        })
        .await
        .unwrap()
        .is_empty()
    );
}

async fn an_expired_lease_is_reclaimed_and_the_old_worker_is_fenced_off(db: TestDb) {
    let q = db
        .open(QueueOptions {
            lease_s: 0.2,
            backoff_base_s: 0.0,
            ..Default::default()
        })
        .await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let first = q.claim("w1").await.unwrap().unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let second = q
        .claim("w2")
        .await
        .unwrap()
        .expect("reclaimed after expiry");
    assert_eq!((second.id, second.attempt), (e.id, 2));
    let old = first.lease();
    let progress = Progress {
        episode: 3,
        episodes: 10,
        best_reward: None,
        payload: json!(null),
    };
    for result in [
        q.heartbeat(&old).await.map(|_| ()),
        q.progress(&old, &progress).await.map(|_| ()),
        q.add_artifact(&old, ArtifactKind::Gcode, "artifacts/1/1/path.gcode")
            .await,
        q.finish_succeeded(&old).await,
    ] {
        assert!(
            matches!(result, Err(QueueError::LeaseLost { .. })),
            "{result:?}"
        );
    }
    // Nothing the fenced-off worker tried was stored.
    assert!(q.artifacts(e.id).await.unwrap().is_empty());
    let rec = q.get(e.id).await.unwrap().unwrap();
    assert_eq!(rec.state, JobState::Running);
    assert!(rec.progress.is_none());
    assert_eq!(rec.worker_id.as_deref(), Some("w2"));
    q.finish_succeeded(&second.lease()).await.unwrap();
}

async fn a_job_whose_lease_keeps_expiring_fails_after_max_attempts_with_the_reason(db: TestDb) {
    let q = db
        .open(QueueOptions {
            lease_s: 0.1,
            backoff_base_s: 0.0,
            max_attempts: 2,
            ..Default::default()
        })
        .await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    for attempt in 1..=2 {
        let job = q.claim("crashy").await.unwrap().unwrap();
        assert_eq!(job.attempt, attempt);
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    assert!(q.claim("crashy").await.unwrap().is_none());
    let rec = q.get(e.id).await.unwrap().unwrap();
    assert_eq!(rec.state, JobState::Failed);
    let error = rec.error.unwrap();
    assert!(
        error.contains("2 attempts") && error.contains("crashy"),
        "{error}"
    );
}

async fn backoff_delays_the_retry_of_an_expired_job(db: TestDb) {
    let q = db
        .open(QueueOptions {
            lease_s: 0.1,
            backoff_base_s: 3600.0,
            ..Default::default()
        })
        .await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    q.claim("w1").await.unwrap().unwrap();
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(
        q.claim("w2").await.unwrap().is_none(),
        "must wait out the backoff"
    );
    let rec = q.get(e.id).await.unwrap().unwrap();
    assert_eq!(rec.state, JobState::Queued);
    assert!(rec.error.unwrap().contains("lost"));
}

async fn cancel_is_immediate_when_queued_and_cooperative_when_running(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let queued = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    assert_eq!(q.cancel(queued.id).await.unwrap(), JobState::Cancelled);
    assert_eq!(
        q.get(queued.id).await.unwrap().unwrap().state,
        JobState::Cancelled
    );
    assert!(
        q.claim("w").await.unwrap().is_none(),
        "a cancelled job is never claimed"
    );
    assert!(matches!(
        q.cancel(queued.id).await,
        Err(QueueError::Conflict {
            state: JobState::Cancelled,
            ..
        })
    ));
    assert!(matches!(
        q.cancel(9999).await,
        Err(QueueError::NotFound(9999))
    ));

    let running = q.enqueue(spec(2), EnqueueOptions::default()).await.unwrap();
    let job = q.claim("w").await.unwrap().unwrap();
    assert!(!q.cancel_requested(running.id).await.unwrap());
    assert_eq!(q.cancel(running.id).await.unwrap(), JobState::Running);
    assert!(q.cancel_requested(running.id).await.unwrap());
    assert!(q.heartbeat(&job.lease()).await.unwrap().cancel_requested);
    q.finish_cancelled(&job.lease()).await.unwrap();
    assert_eq!(
        q.get(running.id).await.unwrap().unwrap().state,
        JobState::Cancelled
    );
}

async fn release_gives_the_job_back_with_the_same_attempt_number(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let job = q.claim("w1").await.unwrap().unwrap();
    q.add_artifact(
        &job.lease(),
        ArtifactKind::Checkpoint,
        "artifacts/1/1/checkpoint",
    )
    .await
    .unwrap();
    q.release(&job.lease()).await.unwrap();
    let again = q.claim("w2").await.unwrap().unwrap();
    assert_eq!((again.id, again.attempt), (e.id, 1));
    let ckpt = q.latest_checkpoint(e.id).await.unwrap().unwrap();
    assert_eq!(ckpt.path, "artifacts/1/1/checkpoint");
}

async fn artifacts_are_recorded_per_attempt_and_the_latest_checkpoint_wins(db: TestDb) {
    let q = db
        .open(QueueOptions {
            lease_s: 0.1,
            backoff_base_s: 0.0,
            ..Default::default()
        })
        .await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let a1 = q.claim("w1").await.unwrap().unwrap();
    q.add_artifact(
        &a1.lease(),
        ArtifactKind::Checkpoint,
        "artifacts/1/1/checkpoint",
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(150)).await;
    let a2 = q.claim("w2").await.unwrap().unwrap();
    assert_eq!(
        q.latest_checkpoint(e.id).await.unwrap().unwrap().attempt,
        1,
        "attempt 2 resumes from attempt 1's checkpoint"
    );
    q.add_artifact(
        &a2.lease(),
        ArtifactKind::Checkpoint,
        "artifacts/1/2/checkpoint",
    )
    .await
    .unwrap();
    q.add_artifact(&a2.lease(), ArtifactKind::Gcode, "artifacts/1/2/path.gcode")
        .await
        .unwrap();
    let latest = q.latest_checkpoint(e.id).await.unwrap().unwrap();
    assert_eq!(
        (latest.attempt, latest.path.as_str()),
        (2, "artifacts/1/2/checkpoint")
    );
    assert_eq!(q.artifacts(e.id).await.unwrap().len(), 3);
    for bad in ["/etc/passwd", "artifacts/../../x", ""] {
        assert!(matches!(
            q.add_artifact(&a2.lease(), ArtifactKind::Result, bad).await,
            Err(QueueError::Invalid { .. })
        ));
    }
    assert_eq!(
        jobs::artifact_dir(std::path::Path::new("/d"), 7, 2),
        std::path::PathBuf::from("/d/artifacts/7/2")
    );
}

async fn list_pages_newest_first_and_filters_by_state(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let mut ids = vec![];
    for i in 0..7 {
        ids.push(
            q.enqueue(spec(i), EnqueueOptions::default())
                .await
                .unwrap()
                .id,
        );
    }
    q.cancel(ids[2]).await.unwrap();
    q.cancel(ids[5]).await.unwrap();
    let mut seen = vec![];
    let mut before = None;
    loop {
        let page = q
            .list(&ListQuery {
                state: None,
                before_id: before,
                limit: 3,
            })
            .await
            .unwrap();
        if page.is_empty() {
            break;
        }
        before = Some(page.last().unwrap().id);
        seen.extend(page.iter().map(|j| j.id));
    }
    let mut expected = ids.clone();
    expected.reverse();
    assert_eq!(seen, expected);
    let cancelled: Vec<i64> = q
        .list(&ListQuery {
            state: Some(JobState::Cancelled),
            before_id: None,
            limit: 50,
        })
        .await
        .unwrap()
        .iter()
        .map(|j| j.id)
        .collect();
    assert_eq!(cancelled, vec![ids[5], ids[2]]);
    let counts: HashMap<JobState, i64> = q.counts_by_state().await.unwrap().into_iter().collect();
    assert_eq!(counts[&JobState::Queued], 5);
    assert_eq!(counts[&JobState::Cancelled], 2);
    assert_eq!(counts[&JobState::Running], 0);
    assert!(q.oldest_queued_age_s().await.unwrap().unwrap() >= 0.0);
    q.ping().await.unwrap();
}

async fn concurrent_tasks_with_separate_pools_never_claim_a_job_twice(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    for i in 0..200 {
        q.enqueue(spec(i), EnqueueOptions::default()).await.unwrap();
    }
    let mut handles = vec![];
    for w in 0..6 {
        let url = db.url.clone();
        handles.push(tokio::spawn(async move {
            let q = Queue::connect(&url, QueueOptions::default()).await.unwrap();
            let mut claimed = vec![];
            while let Some(job) = q.claim(&format!("task{w}")).await.unwrap() {
                claimed.push(job.id);
                q.finish_succeeded(&job.lease()).await.unwrap();
            }
            claimed
        }));
    }
    let mut all = vec![];
    for h in handles {
        all.extend(h.await.unwrap());
    }
    let unique: HashSet<i64> = all.iter().copied().collect();
    assert_eq!(all.len(), 200, "every job claimed once");
    assert_eq!(unique.len(), 200, "no job claimed twice");
    let counts: HashMap<JobState, i64> = q.counts_by_state().await.unwrap().into_iter().collect();
    assert_eq!(counts[&JobState::Succeeded], 200);
}

/// Not a test on its own: the body each child process of
/// `several_processes_never_claim_a_job_twice` runs (it does nothing without the env vars).
#[tokio::test]
async fn child_process_claim_loop() {
    let (Ok(db), Ok(worker)) = (
        std::env::var("JOBS_TEST_DB"),
        std::env::var("JOBS_TEST_WORKER"),
    ) else {
        return;
    };
    let url: DatabaseUrl = db.parse().unwrap();
    let q = Queue::connect(&url, QueueOptions::default()).await.unwrap();
    while let Some(job) = q.claim(&worker).await.unwrap() {
        println!("CLAIM {} {}", job.id, job.attempt);
        q.progress(
            &job.lease(),
            &Progress {
                episode: 1,
                episodes: 1,
                best_reward: Some(0.0),
                payload: json!({"worker": worker}),
            },
        )
        .await
        .unwrap();
        q.finish_succeeded(&job.lease()).await.unwrap();
    }
}

async fn several_processes_never_claim_a_job_twice(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let n_jobs = 300;
    for i in 0..n_jobs {
        q.enqueue(spec(i), EnqueueOptions::default()).await.unwrap();
    }
    let exe = std::env::current_exe().unwrap();
    let children: Vec<_> = (0..4)
        .map(|w| {
            Command::new(&exe)
                .args([
                    "--exact",
                    "child_process_claim_loop",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env("JOBS_TEST_DB", db.url_arg())
                .env("JOBS_TEST_WORKER", format!("proc{w}"))
                .stdout(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut claims: Vec<i64> = vec![];
    let mut per_process = vec![];
    for child in children {
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "child failed: {out:?}");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let mine: Vec<i64> = stdout
            .lines()
            // The harness may print "test … ... " on the same line as the first claim.
            .filter_map(|l| l.find("CLAIM ").map(|at| &l[at + 6..]))
            .map(|l| l.split(' ').next().unwrap().parse().unwrap())
            .collect();
        per_process.push(mine.len());
        claims.extend(mine);
    }
    let unique: HashSet<i64> = claims.iter().copied().collect();
    assert_eq!(
        claims.len(),
        n_jobs as usize,
        "claims per process: {per_process:?}"
    );
    assert_eq!(unique.len(), n_jobs as usize, "a job was claimed twice");
    let counts: HashMap<JobState, i64> = q.counts_by_state().await.unwrap().into_iter().collect();
    assert_eq!(counts[&JobState::Succeeded], n_jobs as i64);
    // Each job has exactly one 'running' state event: one claim in the database too.
    for id in [1, n_jobs as i64 / 2, n_jobs as i64] {
        let running = q
            .events_after(id, 0, 100)
            .await
            .unwrap()
            .into_iter()
            .filter(|e| e.kind == EventKind::State && e.payload["state"] == "running")
            .count();
        assert_eq!(running, 1, "job {id}");
    }
}

async fn prints_are_stored_with_their_job_in_order_and_refused_for_an_unknown_one(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    assert!(q.prints(e.id).await.unwrap().is_empty());
    let first = q
        .add_print(
            e.id,
            Some("bench print"),
            &serde_json::json!({"rms_m": 0.001}),
        )
        .await
        .unwrap();
    let second = q
        .add_print(e.id, None, &serde_json::json!({"rms_m": 0.002}))
        .await
        .unwrap();
    assert!(second.id > first.id);
    let stored = q.prints(e.id).await.unwrap();
    assert_eq!(stored, vec![first.clone(), second]);
    assert_eq!(stored[0].label.as_deref(), Some("bench print"));
    assert_eq!(stored[0].comparison["rms_m"], 0.001);
    assert!(stored[0].created_at.ends_with('Z'));
    let missing = q
        .add_print(e.id + 100, None, &serde_json::json!({}))
        .await
        .unwrap_err();
    assert!(
        matches!(missing, jobs::QueueError::NotFound(_)),
        "{missing}"
    );
}

on_both_backends!(
    a_job_runs_through_its_states_and_emits_events,
    priority_then_age_orders_claims,
    idempotency_key_returns_the_first_job_and_refuses_a_different_spec,
    an_invalid_spec_is_not_stored,
    an_expired_lease_is_reclaimed_and_the_old_worker_is_fenced_off,
    a_job_whose_lease_keeps_expiring_fails_after_max_attempts_with_the_reason,
    backoff_delays_the_retry_of_an_expired_job,
    cancel_is_immediate_when_queued_and_cooperative_when_running,
    release_gives_the_job_back_with_the_same_attempt_number,
    artifacts_are_recorded_per_attempt_and_the_latest_checkpoint_wins,
    list_pages_newest_first_and_filters_by_state,
    concurrent_tasks_with_separate_pools_never_claim_a_job_twice,
    several_processes_never_claim_a_job_twice,
    prints_are_stored_with_their_job_in_order_and_refused_for_an_unknown_one,
    an_idle_worker_is_woken_by_an_enqueue_on_postgres_and_polls_on_sqlite,
    concurrent_enqueues_with_one_idempotency_key_make_one_job,
);

/// A worker stopped (SIGSTOP, a paused VM) inside a transaction that locks its job's row, as
/// `add_artifact` does: the expired job's recovery waits on that lock, so without a limit on idle
/// transactions the job could not be taken over for as long as the worker stays stopped. The
/// queue's sessions end such a transaction after one lease (at least 5 s).
#[tokio::test]
async fn a_stopped_worker_s_open_transaction_cannot_keep_its_job_from_being_taken_over() {
    use sqlx::Connection;
    let db = TestDb::postgres().await;
    let opts = QueueOptions {
        lease_s: 0.2,
        backoff_base_s: 0.0,
        ..Default::default()
    };
    let q = db.open(opts.clone()).await;
    let e = q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let _first = q.claim("w1").await.unwrap().unwrap();
    let DatabaseUrl::Postgres(url) = &db.url else {
        unreachable!("a PostgreSQL database")
    };
    let session = jobs::queue::postgres_session_options(url, &opts).unwrap();
    let mut stopped = sqlx::PgConnection::connect_with(&session).await.unwrap();
    sqlx::raw_sql("BEGIN").execute(&mut stopped).await.unwrap();
    sqlx::query("SELECT id FROM jobs WHERE id = $1 FOR UPDATE")
        .bind(e.id)
        .fetch_one(&mut stopped)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let started = std::time::Instant::now();
    let second = tokio::time::timeout(Duration::from_secs(20), q.claim("w2"))
        .await
        .expect("the claim does not wait for the stopped worker forever")
        .unwrap()
        .expect("the expired job is taken over");
    assert_eq!((second.id, second.attempt), (e.id, 2));
    let waited = started.elapsed().as_secs_f64();
    assert!(
        waited >= 0.8 * jobs::queue::IDLE_IN_TRANSACTION_MIN_S,
        "the lock was held until the server ended the session ({waited:.1} s)"
    );
    // The stopped worker's session was ended by the server.
    assert!(sqlx::query("SELECT 1").execute(&mut stopped).await.is_err());
}

async fn an_idle_worker_is_woken_by_an_enqueue_on_postgres_and_polls_on_sqlite(db: TestDb) {
    let q = db.open(QueueOptions::default()).await;
    let mut wake = q.wake_ups(jobs::WakeTopic::Jobs).await.unwrap();
    let postgres = db.url.backend() == jobs::Backend::Postgres;
    assert_eq!(wake.notifies(), postgres);
    let producer = q.clone();
    let enqueued = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(200)).await;
        producer
            .enqueue(spec(1), EnqueueOptions::default())
            .await
            .unwrap()
    });
    let started = std::time::Instant::now();
    let woken = wake.wait(Duration::from_secs(3)).await;
    let waited = started.elapsed();
    let id = enqueued.await.unwrap().id;
    if postgres {
        assert_eq!(woken, Some(id), "the notification names the job");
        assert!(waited < Duration::from_secs(2), "woken after {waited:?}");
    } else {
        assert_eq!(woken, None);
        assert!(waited >= Duration::from_secs(3), "a plain poll: {waited:?}");
    }
    // An event tail is woken by the job's events (its state event on the claim here).
    let mut events = q.wake_ups(jobs::WakeTopic::Events).await.unwrap();
    let job = q.claim("w1").await.unwrap().unwrap();
    if postgres {
        assert_eq!(events.wait(Duration::from_secs(2)).await, Some(job.id));
    }
}

async fn concurrent_enqueues_with_one_idempotency_key_make_one_job(db: TestDb) {
    let mut handles = vec![];
    for _ in 0..6 {
        let url = db.url.clone();
        handles.push(tokio::spawn(async move {
            let q = Queue::connect(&url, QueueOptions::default()).await.unwrap();
            q.enqueue(
                spec(5),
                EnqueueOptions {
                    idempotency_key: Some("same".into()),
                    ..Default::default()
                },
            )
            .await
            .unwrap()
        }));
    }
    let mut results = vec![];
    for h in handles {
        results.push(h.await.unwrap());
    }
    let ids: HashSet<i64> = results.iter().map(|e| e.id).collect();
    assert_eq!(ids.len(), 1, "one job for one key: {results:?}");
    assert_eq!(results.iter().filter(|e| e.created).count(), 1);
}
