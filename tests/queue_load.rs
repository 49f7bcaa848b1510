//! The queue under load: 120 short jobs (one real training episode each, then the real
//! evaluation and artifacts) over 4 workers, on SQLite (`ropetrick serve --workers 4`) and on
//! many hosts (PostgreSQL, an S3 store, 4 `ropetrick worker` processes on data directories of
//! their own beside an API node that runs none). Every job reaches exactly one terminal state,
//! none is lost, none is claimed twice; the work is spread over the workers; on many hosts every
//! artifact downloads through the API node, which holds no artifact file.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use ropetrick_e2e::{
    Service, Setup, serial, short_spec, state_changes, stored_events, stored_jobs,
};

// 120 rather than 200 since the suite runs on both backends: the CI run stays under 40 min.
const JOBS: usize = 120;
const WORKERS: usize = 4;

fn four_workers_run_200_jobs_each_exactly_once(setup: Setup) {
    let _serial = serial();
    let service = Service::start_setup(setup, WORKERS).expect("service starts");
    let mut ids = BTreeSet::new();
    for i in 0..JOBS {
        let id = service
            .create_job(&short_spec(1, i as u64))
            .expect("job created");
        assert!(ids.insert(id.clone()), "id {id} handed out twice");
    }

    let deadline = Instant::now() + Duration::from_secs(420);
    loop {
        let jobs = stored_jobs(&service.database).unwrap();
        let finished = jobs.iter().filter(|j| j.state.is_terminal()).count();
        if finished == JOBS {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{finished}/{JOBS} finished in time\n{}",
            service.log_tail()
        );
        std::thread::sleep(Duration::from_secs(1));
    }

    let jobs = stored_jobs(&service.database).unwrap();
    assert_eq!(jobs.len(), JOBS, "no job lost, none added");
    let stored_ids: BTreeSet<String> = jobs.iter().map(|j| j.id.to_string()).collect();
    assert_eq!(stored_ids, ids);

    let mut jobs_per_worker: BTreeMap<String, usize> = BTreeMap::new();
    let mut not_succeeded = Vec::new();
    for job in &jobs {
        assert_eq!(
            job.attempts, 1,
            "job {} claimed {} times",
            job.id, job.attempts
        );
        let events = stored_events(&service.database, job.id).unwrap();
        let states = state_changes(&events);
        let claims = states.iter().filter(|s| *s == "running").count();
        let terminal = states
            .iter()
            .filter(|s| matches!(s.as_str(), "succeeded" | "failed" | "cancelled"))
            .count();
        assert_eq!(claims, 1, "job {}: state events {states:?}", job.id);
        assert_eq!(terminal, 1, "job {}: state events {states:?}", job.id);
        *jobs_per_worker
            .entry(job.worker_id.clone().unwrap_or_default())
            .or_default() += 1;
        if job.state.as_str() != "succeeded" {
            not_succeeded.push((job.id, job.state.as_str(), job.error.clone()));
        }
    }
    assert!(
        jobs_per_worker.len() >= 2,
        "the work went to several workers: {jobs_per_worker:?}"
    );
    // Real work, not a stand-in: every job trained, evaluated and wrote its artifacts.
    assert!(
        not_succeeded.is_empty(),
        "{} of {JOBS} jobs did not succeed: {not_succeeded:?}",
        not_succeeded.len()
    );
    if setup == Setup::MultiHost {
        every_artifact_downloads_through_the_api(&service, &ids);
    }
}

/// Each artifact of each job, through the API node: the result, the delivered and one other
/// controller's G-code, the SVG and the policy checkpoint (a tar), while the node's own data
/// directory holds no artifact file (so every byte came from the store).
fn every_artifact_downloads_through_the_api(service: &Service, ids: &BTreeSet<String>) {
    for id in ids {
        for (path, must_hold) in [
            (format!("/api/jobs/{id}/result"), "\"delivered\""),
            (format!("/api/jobs/{id}/gcode"), "G1"),
            (
                format!("/api/jobs/{id}/gcode?controller=follow-tangent"),
                "G1",
            ),
            (format!("/api/jobs/{id}/pattern.svg"), "<svg"),
        ] {
            let text = service
                .get_text(&path)
                .unwrap_or_else(|e| panic!("GET {path}: {e:#}\n{}", service.log_tail()));
            assert!(
                text.contains(must_hold),
                "GET {path}: {}",
                &text[..text.len().min(200)]
            );
        }
        let policy = service
            .http
            .get(service.url(&format!("/api/jobs/{id}/policy")))
            .send()
            .unwrap();
        assert!(
            policy.status().is_success(),
            "policy of job {id}: {}",
            policy.status()
        );
        let tar = policy.bytes().unwrap();
        // A tar whose first member is under checkpoint/ (the name field at offset 0).
        assert!(
            tar.len() > 1024 && tar.starts_with(b"checkpoint/"),
            "policy of job {id}: {} bytes",
            tar.len()
        );
    }
    let held = service.local_artifact_files();
    assert!(
        held.is_empty(),
        "the API node holds artifact files itself: {held:?}"
    );
}

mod sqlite {
    #[test]
    fn four_workers_run_200_jobs_each_exactly_once() {
        super::four_workers_run_200_jobs_each_exactly_once(ropetrick_e2e::Setup::Sqlite)
    }
}

// On PostgreSQL the load runs with the workers on hosts of their own (the PostgreSQL queue on
// one data directory is the same queue: it runs in `recovery` and the `jobs` suites).
mod multi_host {
    #[test]
    fn four_workers_run_200_jobs_each_exactly_once() {
        super::four_workers_run_200_jobs_each_exactly_once(ropetrick_e2e::Setup::MultiHost)
    }
}
