//! Load benchmark of the HTTP service (BENCHMARKS.md "## Service"): 64 concurrent clients on
//! `GET /api/jobs/{id}` and on `POST /api/jobs`, throughput and p50/p99 latency, while jobs
//! train, and the delay from a progress write to its SSE event at a client.
//!
//! With `ROPETRICK_BIN` set to a built `ropetrick` binary, the jobs train in real worker
//! processes (`ropetrick worker`, `LOAD_WORKERS` of them, default 2) on the same SQLite file as
//! the server: each claims a long training job and writes a progress event per episode, and an
//! SSE client of one of those jobs measures, for every event written during the load, the time
//! from the worker's write (the event's `created_at`, SQLite's clock) to its arrival. Without it,
//! a task in this process writes a progress event every 50 ms instead (no training).
//!
//! Either way, a second measurement times the delay precisely on a quiet server: from the
//! return of `Queue::progress` (as a worker calls it) to the event's arrival, 100 events.
//!
//! The server and the 64 clients share this process; the workers, when there are any, share the
//! machine's cores with them, which is the point.
//!
//! Run: `ROPETRICK_BIN=target/debug/ropetrick cargo bench -p server --bench service_load`
//! (env LOAD_SECONDS per phase, default 10; LOAD_WORKERS, default 2).

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use jobs::{Progress, Queue};
use serde_json::{Value, json};
use server::{Server, ServerConfig};

const CLIENTS: usize = 64;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let idx = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

fn report(name: &str, mut lat_s: Vec<f64>, wall_s: f64) {
    lat_s.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{name}: {} requests in {wall_s:.1} s, {CLIENTS} clients, {:.0} req/s, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        lat_s.len(),
        lat_s.len() as f64 / wall_s,
        percentile(&lat_s, 0.50) * 1e3,
        percentile(&lat_s, 0.99) * 1e3,
        lat_s.last().copied().unwrap_or(0.0) * 1e3,
    );
}

/// 64 clients, each sending requests back to back until `duration` has passed.
async fn run_clients<F, Fut>(duration: Duration, make: F) -> (Vec<f64>, f64)
where
    F: Fn(reqwest::Client, usize) -> Fut + Send + Sync + 'static + Clone,
    Fut: std::future::Future<Output = reqwest::StatusCode> + Send,
{
    let start = Instant::now();
    let deadline = start + duration;
    let mut handles = vec![];
    for c in 0..CLIENTS {
        let make = make.clone();
        handles.push(tokio::spawn(async move {
            let http = reqwest::Client::new();
            let mut lat = vec![];
            let mut i = 0;
            while Instant::now() < deadline {
                let t = Instant::now();
                let status = make(http.clone(), c * 1_000_000 + i).await;
                assert!(status.is_success(), "request failed: {status}");
                lat.push(t.elapsed().as_secs_f64());
                i += 1;
            }
            lat
        }));
    }
    let mut all = vec![];
    for h in handles {
        all.extend(h.await.unwrap());
    }
    (all, start.elapsed().as_secs_f64())
}

fn unix_now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// An event's `created_at` ("2026-12-14T18:18:26.262Z", written by SQLite) in Unix seconds.
fn created_at_unix_s(text: &str) -> f64 {
    let at = time::OffsetDateTime::parse(text, &time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|e| panic!("created_at {text:?}: {e}"));
    at.unix_timestamp_nanos() as f64 * 1e-9
}

/// Reads an SSE response into (event name, data JSON) pairs, calling `on_event` for each.
async fn read_sse(mut resp: reqwest::Response, mut on_event: impl FnMut(&str, Value) -> bool) {
    let mut buf = String::new();
    while let Some(chunk) = resp.chunk().await.unwrap() {
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let mut name = "message";
            let mut data = String::new();
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    name = v.trim();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim_start());
                }
            }
            let value = serde_json::from_str(&data).unwrap_or(Value::Null);
            if !on_event(name, value) {
                return;
            }
        }
    }
}

/// The jobs' trainers during the load: real worker processes, or a task writing progress.
enum Training {
    Workers {
        children: Vec<Child>,
        jobs: Vec<i64>,
        log_dir: std::path::PathBuf,
    },
    Synthetic {
        writing: Arc<AtomicBool>,
        writer: tokio::task::JoinHandle<()>,
        job: i64,
    },
}

impl Training {
    fn watched_job(&self) -> i64 {
        match self {
            Training::Workers { jobs, .. } => jobs[0],
            Training::Synthetic { job, .. } => *job,
        }
    }

    /// Fails the benchmark if a worker process has died.
    fn check_alive(&mut self) {
        if let Training::Workers {
            children, log_dir, ..
        } = self
        {
            for (i, child) in children.iter_mut().enumerate() {
                if let Some(status) = child.try_wait().unwrap() {
                    let log = std::fs::read_to_string(log_dir.join(format!("worker-{i}.log")))
                        .unwrap_or_default();
                    panic!("worker {i} exited ({status}) during the benchmark; its log:\n{log}");
                }
            }
        }
    }

    async fn stop(self, http: &reqwest::Client, base: &str) {
        match self {
            Training::Workers {
                mut children, jobs, ..
            } => {
                for id in jobs {
                    let _ = http
                        .post(format!("{base}/api/jobs/{id}/cancel"))
                        .send()
                        .await;
                }
                for child in &mut children {
                    let _ = child.kill();
                    let _ = child.wait();
                }
            }
            Training::Synthetic {
                writing, writer, ..
            } => {
                writing.store(false, Ordering::Relaxed);
                writer.await.unwrap();
            }
        }
    }
}

async fn create_job(http: &reqwest::Client, base: &str, spec: &Value) -> i64 {
    let job: Value = http
        .post(format!("{base}/api/jobs"))
        .json(spec)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    job["id"].as_i64().unwrap()
}

async fn start_training(
    queue: &Queue,
    http: &reqwest::Client,
    base: &str,
    data_dir: &std::path::Path,
) -> Training {
    // A budget no run of this benchmark reaches: the jobs train until they are cancelled.
    let spec = json!({"target": {"preset": "line"}, "training": {"episodes": 100000}});
    let Some(bin) = std::env::var_os("ROPETRICK_BIN") else {
        println!(
            "training: none (ROPETRICK_BIN unset): one task writes a progress event every 50 ms"
        );
        let job = create_job(http, base, &spec).await;
        let lease = queue.claim("bench-worker").await.unwrap().unwrap().lease();
        let writing = Arc::new(AtomicBool::new(true));
        let writer = {
            let (queue, writing) = (queue.clone(), writing.clone());
            tokio::spawn(async move {
                let mut episode = 0;
                while writing.load(Ordering::Relaxed) {
                    episode += 1;
                    let progress = Progress {
                        episode,
                        episodes: 100_000,
                        best_reward: Some(-1.0),
                        payload: json!({"episode_return": -1.0}),
                    };
                    queue.progress(&lease, &progress).await.unwrap();
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            })
        };
        return Training::Synthetic {
            writing,
            writer,
            job,
        };
    };
    let workers: usize = env_or("LOAD_WORKERS", 2);
    // The training jobs go in first, so the workers claim them and not the jobs the POST
    // phase creates (the queue takes the oldest at equal priority).
    let mut jobs = vec![];
    for _ in 0..workers {
        jobs.push(create_job(http, base, &spec).await);
    }
    let log_dir = data_dir.join("worker-logs");
    std::fs::create_dir_all(&log_dir).unwrap();
    let mut children = vec![];
    for i in 0..workers {
        let log = std::fs::File::create(log_dir.join(format!("worker-{i}.log"))).unwrap();
        let child = Command::new(&bin)
            .arg("worker")
            .arg("--data-dir")
            .arg(data_dir)
            .arg("--poll-ms=100")
            .arg("--torch-threads=1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", bin.to_string_lossy()));
        children.push(child);
    }
    let mut training = Training::Workers {
        children,
        jobs: jobs.clone(),
        log_dir,
    };
    // Wait until every training job has reported an episode: the workers are training.
    let waited = Instant::now();
    loop {
        training.check_alive();
        let mut all_training = true;
        for id in &jobs {
            let job = get_job(http, base, *id).await;
            all_training &=
                job["state"] == "running" && job["progress"]["episode"].as_i64() >= Some(1);
        }
        if all_training {
            break;
        }
        assert!(
            waited.elapsed() < Duration::from_secs(300),
            "the workers did not start training within 5 minutes"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    println!(
        "training: {workers} `ropetrick worker` processes ({}), each on its own job, training for {:.1} s before the load starts",
        bin.to_string_lossy(),
        waited.elapsed().as_secs_f64()
    );
    training
}

#[tokio::main]
async fn main() {
    let phase = Duration::from_secs_f64(env_or("LOAD_SECONDS", 10.0));
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new("127.0.0.1:0".parse().unwrap(), dir.path().into());
    config.api_token = None;
    let server = Server::bind(config).await.unwrap();
    let base = format!("http://{}", server.local_addr().unwrap());
    let queue = server.state().queue.clone();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let serving = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    let http = reqwest::Client::new();

    // First, while nothing else runs: the precise delay on a quiet server.
    quiet_sse_delay(&queue, &http, &base).await;

    let mut training = start_training(&queue, &http, &base, dir.path()).await;
    let watched = training.watched_job();

    // An SSE client of a training job: the delay of each progress event written from now on.
    let delays_s = Arc::new(Mutex::new(Vec::<f64>::new()));
    let measuring = Arc::new(AtomicBool::new(true));
    let load_start_unix_s = unix_now_s();
    let follower = {
        let (delays_s, measuring) = (delays_s.clone(), measuring.clone());
        let resp = http
            .get(format!("{base}/api/jobs/{watched}/events"))
            .send()
            .await
            .unwrap();
        tokio::spawn(async move {
            read_sse(resp, |name, data| {
                let arrived = unix_now_s();
                if name == "progress" {
                    let written = created_at_unix_s(data["created_at"].as_str().unwrap());
                    // The stream replays the history first: only events written under load count.
                    if written >= load_start_unix_s {
                        delays_s.lock().unwrap().push(arrived - written);
                    }
                }
                measuring.load(Ordering::Relaxed)
            })
            .await;
        })
    };
    let episode_before = job_episode(&http, &base, watched).await;

    let get_url = Arc::new(format!("{base}/api/jobs/{watched}"));
    let (lat, wall) = run_clients(phase, move |http, _| {
        let url = get_url.clone();
        async move { http.get(url.as_str()).send().await.unwrap().status() }
    })
    .await;
    report("GET /api/jobs/{id}", lat, wall);
    training.check_alive();

    let post_url = Arc::new(format!("{base}/api/jobs"));
    let (lat, wall) = run_clients(phase, move |http, n| {
        let url = post_url.clone();
        async move {
            let body = json!({"target": {"preset": "line"}, "training": {"seed": n}});
            http.post(url.as_str())
                .json(&body)
                .send()
                .await
                .unwrap()
                .status()
        }
    })
    .await;
    report("POST /api/jobs", lat, wall);
    training.check_alive();
    let load_s = unix_now_s() - load_start_unix_s;
    let episodes_under_load = job_episode(&http, &base, watched).await - episode_before;

    measuring.store(false, Ordering::Relaxed);
    let mut delays = std::mem::take(&mut *delays_s.lock().unwrap());
    delays.sort_by(|a, b| a.total_cmp(b));
    if delays.is_empty() {
        println!("progress write -> SSE event under load: no event arrived");
    } else {
        println!(
            "progress write -> SSE event under load (job {watched}, {episodes_under_load} episodes in {load_s:.1} s): {} events, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (created_at has ms resolution)",
            delays.len(),
            percentile(&delays, 0.5) * 1e3,
            percentile(&delays, 0.99) * 1e3,
            delays.last().unwrap() * 1e3
        );
    }
    training.stop(&http, &base).await;
    follower.abort();
    let _ = stop_tx.send(());
    serving.await.unwrap().unwrap();
}

async fn get_job(http: &reqwest::Client, base: &str, id: i64) -> Value {
    http.get(format!("{base}/api/jobs/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn job_episode(http: &reqwest::Client, base: &str, id: i64) -> i64 {
    get_job(http, base, id).await["progress"]["episode"]
        .as_i64()
        .unwrap_or(0)
}

/// Progress write -> SSE event on a quiet server, timed in this process: from the return of
/// `Queue::progress` to the event's arrival, 100 events spread over the SSE poll period. Runs
/// first, on an empty queue; the job it claims stays running (the server stops with it).
async fn quiet_sse_delay(queue: &Queue, http: &reqwest::Client, base: &str) {
    let spec = json!({"target": {"preset": "line"}, "training": {"episodes": 100000}});
    let id = create_job(http, base, &spec).await;
    let claimed = queue.claim("bench-sse").await.unwrap().unwrap();
    assert_eq!(claimed.id, id, "the queue held another job");
    let mut resp = http
        .get(format!("{base}/api/jobs/{id}/events"))
        .send()
        .await
        .unwrap();
    let mut buf = String::new();
    while !buf.contains("\"running\"") {
        let chunk = resp.chunk().await.unwrap().unwrap();
        buf.push_str(&String::from_utf8_lossy(&chunk));
    }
    buf.clear();
    let samples = 100;
    let mut delays = vec![];
    for episode in 1..=samples {
        let t = Instant::now();
        let progress = Progress {
            episode,
            episodes: samples,
            best_reward: None,
            payload: Value::Null,
        };
        queue.progress(&claimed.lease(), &progress).await.unwrap();
        let wrote = t.elapsed();
        let marker = format!("\"episode\":{episode},");
        while !buf.contains(&marker) {
            let chunk = resp.chunk().await.unwrap().unwrap();
            buf.push_str(&String::from_utf8_lossy(&chunk));
        }
        delays.push((t.elapsed() - wrote).as_secs_f64());
        buf.clear();
        // Spread writes over the poll period so the samples see its whole range.
        tokio::time::sleep(Duration::from_millis(37)).await;
    }
    delays.sort_by(|a, b| a.total_cmp(b));
    println!(
        "progress write -> SSE event, quiet server: {samples} events, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (SSE poll interval 100 ms)",
        percentile(&delays, 0.5) * 1e3,
        percentile(&delays, 0.99) * 1e3,
        delays.last().unwrap() * 1e3
    );
}
