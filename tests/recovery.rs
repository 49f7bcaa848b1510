//! Failures during training: a worker SIGKILLed mid-training (another resumes from the
//! checkpoint and the job succeeds), the server restarted mid-job (nothing lost), a running
//! job cancelled (cancelled within seconds), a frozen worker's late writes refused; the kill
//! and the freeze also on many hosts (workers on data directories of their own, an S3 store).

use std::time::{Duration, Instant};

use ropetrick_e2e::{
    Backend, Service, Setup, child_pids, progress_episodes, serial, short_spec, state,
    state_changes, stored_artifacts, stored_events, stored_jobs,
};

fn has_checkpoint(service: &Service, id: &str, attempt: u32) -> bool {
    let dir = service
        .data_dir()
        .join("artifacts")
        .join(id)
        .join(attempt.to_string())
        .join("checkpoint");
    std::fs::read_dir(dir)
        .map(|mut d| d.next().is_some())
        .unwrap_or(false)
}

fn episode(job: &serde_json::Value) -> u64 {
    job["progress"]["episode"].as_u64().unwrap_or(0)
}

fn a_killed_worker_s_job_resumes_from_its_checkpoint_elsewhere(setup: Setup) {
    let _serial = serial();
    // No supervised workers: this test starts and kills its own (on many hosts, each on a data
    // directory of its own: the second finds the checkpoint only through the store).
    let service = Service::start_setup(setup, 0).expect("service starts");
    let episodes = 24;
    let id = service.create_job(&short_spec(episodes, 7)).unwrap();

    let mut first = service.start_worker("first").unwrap();
    service
        .wait_for(&id, Duration::from_secs(180), "a few episodes in", |job| {
            episode(job) >= 4
        })
        .unwrap();
    // The checkpoint is on disk and recorded in the database: the row is what the next worker
    // resumes from.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !((service.separate_hosts || has_checkpoint(&service, &id, 1))
        && stored_artifacts(&service.database, id.parse().unwrap())
            .unwrap()
            .iter()
            .any(|a| a.kind == jobs::ArtifactKind::Checkpoint && a.attempt == 1))
    {
        assert!(
            Instant::now() < deadline,
            "no checkpoint written and recorded\n{}",
            service.log_tail()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    first.kill9();
    let killed_at = episode(&service.job(&id).unwrap());
    assert!(killed_at < episodes as u64, "killed mid-training");

    let _second = service.start_worker("second").unwrap();
    let job = service
        .wait_terminal(&id, Duration::from_secs(300))
        .unwrap();
    assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());

    let events = stored_events(&service.database, id.parse().unwrap()).unwrap();
    let progress = progress_episodes(&events);
    let first_attempt: Vec<u64> = progress.iter().filter(|p| p.0 == 1).map(|p| p.1).collect();
    let second_attempt: Vec<u64> = progress.iter().filter(|p| p.0 == 2).map(|p| p.1).collect();
    assert!(
        !first_attempt.is_empty() && !second_attempt.is_empty(),
        "{progress:?}"
    );
    let resumed_at = second_attempt[0];
    // Resumed from a checkpoint (not from episode 1), and no later than where the first stopped.
    assert!(
        resumed_at > 1 && resumed_at <= first_attempt.last().unwrap() + 1,
        "second attempt started at episode {resumed_at}; first attempt: {first_attempt:?}"
    );
    assert_eq!(*second_attempt.last().unwrap(), episodes as u64);
    assert!(
        second_attempt.windows(2).all(|w| w[1] == w[0] + 1),
        "{second_attempt:?}"
    );
    let record = stored_jobs(&service.database)
        .unwrap()
        .into_iter()
        .find(|j| j.id.to_string() == id)
        .unwrap();
    assert_eq!(record.attempts, 2);
    if service.separate_hosts {
        let log = std::fs::read_to_string(service.log_path()).unwrap_or_default();
        assert!(
            log.contains("downloaded the recorded checkpoint from the artifact store"),
            "the second host resumed from the stored checkpoint\n{}",
            service.log_tail()
        );
        let held = service.local_artifact_files();
        assert!(
            held.is_empty(),
            "the API node holds artifact files: {held:?}"
        );
    }
}

fn a_server_restart_mid_job_loses_nothing(backend: Backend) {
    let _serial = serial();
    let mut service = Service::start_on(backend, 1).expect("service starts");
    let episodes = 16;
    let ids: Vec<String> = (0..3)
        .map(|i| service.create_job(&short_spec(episodes, 20 + i)).unwrap())
        .collect();
    service
        .wait_for(
            &ids[0],
            Duration::from_secs(180),
            "a few episodes in",
            |job| episode(job) >= 3,
        )
        .unwrap();

    // SIGTERM: the server shuts down gracefully, the worker checkpoints and gives the job back.
    let mut server = service.server.take().unwrap();
    assert!(
        server.terminate(Duration::from_secs(90)),
        "serve exits cleanly on SIGTERM\n{}",
        service.log_tail()
    );
    let stopped = stored_jobs(&service.database).unwrap();
    assert_eq!(stopped.len(), 3);
    for job in &stopped {
        assert_eq!(
            job.state.as_str(),
            "queued",
            "job {} after shutdown",
            job.id
        );
    }

    service.start_server(1).unwrap();
    for id in &ids {
        let job = service.wait_terminal(id, Duration::from_secs(300)).unwrap();
        assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());
    }
    // The interrupted job went on from the checkpoint taken at shutdown: every episode ran
    // exactly once, across the restart.
    let events = stored_events(&service.database, ids[0].parse().unwrap()).unwrap();
    let progress: Vec<u64> = progress_episodes(&events).iter().map(|p| p.1).collect();
    assert_eq!(progress, (1..=episodes as u64).collect::<Vec<_>>());
    assert_eq!(stored_jobs(&service.database).unwrap().len(), 3);
}

fn cancelling_a_running_job_takes_seconds(backend: Backend) {
    let _serial = serial();
    let service = Service::start_on(backend, 1).expect("service starts");
    let id = service.create_job(&short_spec(100_000, 3)).unwrap();
    service
        .wait_for(&id, Duration::from_secs(180), "training", |job| {
            episode(job) >= 1
        })
        .unwrap();
    let asked = Instant::now();
    service.cancel(&id).unwrap();
    let job = service.wait_terminal(&id, Duration::from_secs(30)).unwrap();
    let took = asked.elapsed();
    assert_eq!(state(&job), "cancelled", "{job}");
    assert!(took < Duration::from_secs(10), "cancel took {took:?}");

    let events = stored_events(&service.database, id.parse().unwrap()).unwrap();
    let states = state_changes(&events);
    assert_eq!(
        states.last().map(String::as_str),
        Some("cancelled"),
        "{states:?}"
    );

    // The worker is free again: the next job runs.
    let next = service.create_job(&short_spec(1, 4)).unwrap();
    let job = service
        .wait_terminal(&next, Duration::from_secs(180))
        .unwrap();
    assert_eq!(state(&job), "succeeded", "{job}");
}

#[test]
fn serve_restarts_a_worker_that_dies() {
    let _serial = serial();
    let mut service = Service::start(1).expect("service starts");
    let server_pid = service.server.as_mut().unwrap().pid();
    let wait_for_child = |not: Option<i32>| {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let children = child_pids(server_pid);
            if let Some(&child) = children.iter().find(|&&c| Some(c) != not) {
                return child;
            }
            assert!(Instant::now() < deadline, "no worker child of serve");
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let first = wait_for_child(None);
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    let second = wait_for_child(Some(first));
    assert_ne!(first, second);
    // The new worker works.
    let id = service.create_job(&short_spec(1, 5)).unwrap();
    let job = service
        .wait_terminal(&id, Duration::from_secs(180))
        .unwrap();
    assert_eq!(state(&job), "succeeded", "{job}");
}

ropetrick_e2e::on_both_backends!(
    a_server_restart_mid_job_loses_nothing,
    cancelling_a_running_job_takes_seconds,
);

mod setups {
    ropetrick_e2e::on_every_setup!(
        a_killed_worker_s_job_resumes_from_its_checkpoint_elsewhere,
        a_frozen_worker_s_late_writes_are_refused,
    );
    use super::{
        a_frozen_worker_s_late_writes_are_refused,
        a_killed_worker_s_job_resumes_from_its_checkpoint_elsewhere,
    };
}

/// PostgreSQL restarted mid-job (every connection dropped), the artifacts in the S3 store: the
/// worker's heartbeats and progress writes fail for a moment and reconnect, the lease holds, and
/// the job ends succeeded in its first attempt, no episode recorded twice, its result served
/// from the store.
#[test]
fn a_postgres_restart_mid_job_keeps_the_attempt() {
    let _serial = serial();
    // A server of its own, so that restarting it disturbs no other test.
    let (server_url, data_dir) = ropetrick_e2e::databases::start_pg_server(false);
    let database: ropetrick_e2e::DatabaseUrl = server_url.parse().unwrap();
    let worker_args = [
        "--lease-s=15",
        "--retry-backoff-s=0.5",
        "--checkpoint-every-s=1",
        "--poll-ms=100",
        "--torch-threads=1",
    ]
    .map(String::from)
    .to_vec();
    // The artifacts go to the S3 store: its uploads, too, must survive the outage.
    let mut service = Service::start_with_store(
        Some(database),
        Some(ropetrick_e2e::databases::s3_store_url()),
        1,
        worker_args,
    )
    .expect("service starts");
    // serve hands the URL to its worker in the environment, never on the command line (which
    // any user of the host can read).
    let server_pid = service.server.as_mut().unwrap().pid();
    let deadline = Instant::now() + Duration::from_secs(30);
    let worker_pid = loop {
        if let Some(&pid) = child_pids(server_pid).first() {
            break pid;
        }
        assert!(Instant::now() < deadline, "no worker child of serve");
        std::thread::sleep(Duration::from_millis(100));
    };
    let cmdline = std::fs::read(format!("/proc/{worker_pid}/cmdline")).unwrap();
    assert!(
        !String::from_utf8_lossy(&cmdline).contains("postgres://"),
        "the worker's command line shows the database URL"
    );
    let environ = std::fs::read(format!("/proc/{worker_pid}/environ")).unwrap();
    assert!(String::from_utf8_lossy(&environ).contains("ROPETRICK_DATABASE_URL=postgres://"));
    assert!(String::from_utf8_lossy(&environ).contains("ROPETRICK_ARTIFACT_STORE=s3://"));
    let episodes = 16;
    let id = service.create_job(&short_spec(episodes, 31)).unwrap();
    service
        .wait_for(&id, Duration::from_secs(180), "a few episodes in", |job| {
            episode(job) >= 3
        })
        .unwrap();
    ropetrick_e2e::databases::restart_pg_server(&data_dir);
    let job = service
        .wait_terminal(&id, Duration::from_secs(300))
        .unwrap();
    assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());
    assert_eq!(job["attempts"], 1, "{job}");
    // Progress events are best effort: one written during the outage may be missing (the
    // worker logs it and trains on), but none repeats and the attempt runs to the end.
    let events = stored_events(&service.database, id.parse().unwrap()).unwrap();
    let progress: Vec<u64> = progress_episodes(&events).iter().map(|p| p.1).collect();
    assert!(progress.windows(2).all(|w| w[0] < w[1]), "{progress:?}");
    assert_eq!(progress.last(), Some(&(episodes as u64)), "{progress:?}");
    let result = service.get_text(&format!("/api/jobs/{id}/result")).unwrap();
    assert!(
        result.contains("\"delivered\""),
        "the result comes from the store"
    );
}

/// A worker frozen past its lease (SIGSTOP) loses the job to another; woken again (SIGCONT),
/// its writes are refused by the attempt fence: it records nothing more, the job ends with the
/// second worker's attempt, and no artifact row but the checkpoints it saved in time is its.
fn a_frozen_worker_s_late_writes_are_refused(setup: Setup) {
    let _serial = serial();
    let service = Service::start_setup(setup, 0).expect("service starts");
    let id = service.create_job(&short_spec(30, 11)).unwrap();
    let job_id: i64 = id.parse().unwrap();
    let first = service.start_worker("first").unwrap();
    service
        .wait_for(&id, Duration::from_secs(180), "a few episodes in", |job| {
            episode(job) >= 2
        })
        .unwrap();
    let frozen = nix::unistd::Pid::from_raw(first.pid());
    nix::sys::signal::kill(frozen, nix::sys::signal::Signal::SIGSTOP).unwrap();
    let _second = service.start_worker("second").unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let job = stored_jobs(&service.database)
            .unwrap()
            .into_iter()
            .find(|j| j.id == job_id)
            .unwrap();
        if job.attempts == 2 && job.worker_id.as_deref() == Some("second") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "not taken over\n{}",
            service.log_tail()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    nix::sys::signal::kill(frozen, nix::sys::signal::Signal::SIGCONT).unwrap();
    let job = service
        .wait_terminal(&id, Duration::from_secs(300))
        .unwrap();
    assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());
    assert_eq!(job["attempts"], 2, "{job}");

    let events = stored_events(&service.database, job_id).unwrap();
    let taken_over = events
        .iter()
        .find(|e| e.attempt == 2)
        .expect("events of attempt 2")
        .id;
    let late: Vec<_> = events
        .iter()
        .filter(|e| e.attempt == 1 && e.id > taken_over)
        .collect();
    assert!(
        late.is_empty(),
        "attempt 1 wrote after the take-over: {late:?}"
    );
    for artifact in stored_artifacts(&service.database, job_id).unwrap() {
        assert!(
            artifact.attempt == 2 || artifact.kind == jobs::ArtifactKind::Checkpoint,
            "a result of the frozen attempt was recorded: {artifact:?}"
        );
    }
    assert!(
        service.log_tail().contains("lease lost") || {
            let log = std::fs::read_to_string(service.log_path()).unwrap_or_default();
            log.contains("lease lost") || log.contains("lease was lost")
        },
        "the frozen worker noticed it lost the lease\n{}",
        service.log_tail()
    );
}

/// Many hosts: the API node restarts while a worker on another host trains on. An event-stream
/// client reconnects with `Last-Event-ID` and, over its two connections, receives every event
/// the database holds for the job exactly once and in order, ending with the final state.
#[test]
fn an_api_node_restart_mid_job_resumes_the_event_stream_exactly_once() {
    use std::io::BufRead;
    let _serial = serial();
    let mut service = Service::start_setup(Setup::MultiHost, 1).expect("service starts");
    let id = service.create_job(&short_spec(16, 31)).unwrap();
    let job_id: i64 = id.parse().unwrap();
    let client = reqwest::blocking::Client::builder()
        .timeout(None)
        .build()
        .unwrap();
    let events_url = service.url(&format!("/api/jobs/{id}/events"));
    // Reads one connection's events (their data JSON) until the server closes it.
    let read_stream = |last_event_id: Option<i64>, stop_after_episode: Option<u64>| {
        let mut request = client
            .get(&events_url)
            .header("Accept", "text/event-stream");
        if let Some(last) = last_event_id {
            request = request.header("Last-Event-ID", last.to_string());
        }
        let response = request.send().expect("the event stream opens");
        assert!(response.status().is_success(), "{}", response.status());
        let mut events: Vec<serde_json::Value> = Vec::new();
        for line in std::io::BufReader::new(response).lines() {
            let Ok(line) = line else { break };
            let Some(data) = line.strip_prefix("data:") else {
                continue;
            };
            let Ok(event) = serde_json::from_str::<serde_json::Value>(data.trim()) else {
                continue;
            };
            if event.get("id").is_none() {
                continue; // the closing `done` event carries the state, not a row
            }
            let episode = event["payload"]["episode"].as_u64().unwrap_or(0);
            events.push(event);
            if stop_after_episode.is_some_and(|stop| episode >= stop) {
                break;
            }
        }
        events
    };
    let first = read_stream(None, Some(3));
    let mut server = service.server.take().unwrap();
    assert!(
        server.terminate(Duration::from_secs(30)),
        "the API node stops cleanly\n{}",
        service.log_tail()
    );
    // The worker is on another host: the job keeps training while no API node runs.
    let during = stored_jobs(&service.database)
        .unwrap()
        .into_iter()
        .find(|j| j.id == job_id)
        .unwrap();
    assert_eq!(
        during.state.as_str(),
        "running",
        "the job outlives the API node"
    );
    std::thread::sleep(Duration::from_secs(2));
    service.start_server(0).unwrap();
    let last = first.last().and_then(|e| e["id"].as_i64());
    let second = read_stream(last, None);

    let received: Vec<i64> = first
        .iter()
        .chain(&second)
        .map(|e| e["id"].as_i64().unwrap())
        .collect();
    let stored: Vec<i64> = stored_events(&service.database, job_id)
        .unwrap()
        .iter()
        .map(|e| e.id)
        .collect();
    assert_eq!(
        received, stored,
        "every stored event exactly once, in order, over the two connections"
    );
    let end = second.last().expect("events after the restart");
    assert_eq!(
        end["payload"]["state"],
        "succeeded",
        "{end}\n{}",
        service.log_tail()
    );
    assert!(
        second.len() > 1,
        "the second connection delivered the events written during and after the restart"
    );
}
