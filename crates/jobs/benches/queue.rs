//! The queue's throughput and latencies on both backends (a bench binary, BENCHMARKS.md
//! "Queue on PostgreSQL"): `cargo bench -p jobs --bench queue [-- --jobs N] [-- --quick]`.
//!
//! - **Claims/s** with 1, 4 and 8 worker processes (this binary re-run as children), each
//!   looping claim → fenced finish until the queue is empty: on a SQLite file (WAL,
//!   synchronous=NORMAL, the product's settings), on PostgreSQL at its default durability and on
//!   PostgreSQL with fsync off (the test server). Every run checks that no job was claimed
//!   twice: every job ends with `attempts = 1` and exactly one `running` state event.
//! - **Wake-up latency**: enqueue → a waiting worker's successful claim, with PostgreSQL's
//!   notifications, and with SQLite's 1 s poll (the worker default).
//! - **SSE latency**: a progress event's commit → a tail woken by its notification has read it.
//! - **Recovery after SIGKILL**: a child holding a 6 s lease (heartbeat every 2 s) is killed;
//!   the time until another worker, claiming every 0.5 s, holds attempt 2 (backoff 0).

#[path = "../tests/support/mod.rs"]
mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use jobs::{
    DatabaseUrl, EnqueueOptions, JobSpec, Progress, Queue, QueueOptions, TargetSpec, WakeTopic,
};
use support::TestDb;

fn spec(seed: u64) -> JobSpec {
    let mut s = JobSpec::new(TargetSpec::Preset {
        preset: "line".into(),
        options: Default::default(),
    });
    s.training.seed = seed;
    s
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Child mode: claim and finish until the queue is empty; print `DONE n first_s last_s`.
async fn claim_loop(url: &str, worker: &str) {
    let url: DatabaseUrl = url.parse().unwrap();
    let q = Queue::connect(&url, QueueOptions::default()).await.unwrap();
    let (mut n, mut first, mut last) = (0u64, 0.0, 0.0);
    while let Some(job) = q.claim(worker).await.unwrap() {
        if n == 0 {
            first = now_s();
        }
        q.finish_succeeded(&job.lease()).await.unwrap();
        n += 1;
        last = now_s();
    }
    println!("DONE {n} {first} {last}");
}

/// Child mode: claim the one job with a 6 s lease and heartbeat every 2 s until killed.
async fn hold_lease(url: &str) {
    let url: DatabaseUrl = url.parse().unwrap();
    let q = Queue::connect(
        &url,
        QueueOptions {
            lease_s: 6.0,
            backoff_base_s: 0.0,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let job = q.claim("holder").await.unwrap().expect("the job");
    println!("HELD {}", job.id);
    loop {
        tokio::time::sleep(Duration::from_secs(2)).await;
        q.heartbeat(&job.lease()).await.unwrap();
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i]
}

enum Backend {
    Sqlite,
    Postgres { name: &'static str, server: String },
}

impl Backend {
    fn name(&self) -> &'static str {
        match self {
            Self::Sqlite => "SQLite file (WAL, synchronous=NORMAL)",
            Self::Postgres { name, .. } => name,
        }
    }

    /// A fresh, empty database (a SQLite file kept in `keep`, or a new PostgreSQL schema).
    async fn fresh(&self, keep: &mut Vec<TestDb>) -> DatabaseUrl {
        match self {
            Self::Sqlite => {
                let db = TestDb::sqlite();
                let url = db.url.clone();
                keep.push(db);
                url
            }
            Self::Postgres { server, .. } => {
                use sqlx::Connection;
                static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
                let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let schema = format!("bench{}_{n}", std::process::id());
                let mut conn = sqlx::PgConnection::connect(server).await.unwrap();
                sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {schema}")))
                    .execute(&mut conn)
                    .await
                    .unwrap();
                DatabaseUrl::Postgres(format!("{server}?options[search_path]={schema}"))
            }
        }
    }
}

/// (claims/s, double claims) for `workers` processes draining `jobs` jobs.
async fn claims_per_s(url: &DatabaseUrl, workers: usize, jobs: u64) -> (f64, u64) {
    let q = Queue::connect(url, QueueOptions::default()).await.unwrap();
    for i in 0..jobs {
        q.enqueue(spec(i), EnqueueOptions::default()).await.unwrap();
    }
    let exe = std::env::current_exe().unwrap();
    let children: Vec<_> = (0..workers)
        .map(|w| {
            Command::new(&exe)
                .env("QUEUE_BENCH_CLAIM", url.to_url())
                .env("QUEUE_BENCH_WORKER", format!("w{w}"))
                .stdout(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let (mut total, mut first, mut last) = (0u64, f64::INFINITY, 0.0f64);
    for child in children {
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "a claiming child failed");
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().find(|l| l.starts_with("DONE ")).unwrap();
        let f: Vec<&str> = line.split(' ').collect();
        let n: u64 = f[1].parse().unwrap();
        total += n;
        if n > 0 {
            first = first.min(f[2].parse().unwrap());
            last = last.max(f[3].parse().unwrap());
        }
    }
    assert_eq!(total, jobs, "every job claimed by some worker");
    let doubles = double_claims(&q, jobs).await;
    q.close().await;
    (total as f64 / (last - first), doubles)
}

/// Jobs claimed more than once: attempts above 1, or more than one `running` state event.
async fn double_claims(q: &Queue, jobs: u64) -> u64 {
    let mut doubles = 0;
    let mut before_id = None;
    let mut seen = 0;
    loop {
        let page = q
            .list(&jobs::ListQuery {
                state: None,
                before_id,
                limit: 500,
            })
            .await
            .unwrap();
        let Some(last) = page.last() else { break };
        before_id = Some(last.id);
        for job in &page {
            seen += 1;
            let running = q
                .events_after(job.id, 0, 100)
                .await
                .unwrap()
                .iter()
                .filter(|e| e.payload["state"] == "running")
                .count();
            if job.attempts != 1 || running != 1 || job.state != jobs::JobState::Succeeded {
                doubles += 1;
            }
        }
    }
    assert_eq!(seen, jobs);
    doubles
}

/// Enqueue → claimed by a worker waiting on wake-ups (`poll` between tries), `samples` times.
async fn wake_latency_ms(url: &DatabaseUrl, samples: usize, poll: Duration) -> Vec<f64> {
    let q = Queue::connect(url, QueueOptions::default()).await.unwrap();
    let worker = q.clone();
    let waiter = tokio::spawn(async move {
        let mut wake = worker.wake_ups(WakeTopic::Jobs).await.unwrap();
        let mut claimed_at = Vec::new();
        while claimed_at.len() < samples {
            match worker.claim("waiter").await.unwrap() {
                Some(job) => {
                    claimed_at.push(Instant::now());
                    worker.finish_succeeded(&job.lease()).await.unwrap();
                }
                None => {
                    wake.wait(poll).await;
                }
            }
        }
        claimed_at
    });
    let mut enqueued_at = Vec::new();
    for i in 0..samples {
        // Irregular gaps, so that the enqueue does not lock step with the poll.
        tokio::time::sleep(Duration::from_millis(150 + (i as u64 * 37) % 200)).await;
        q.enqueue(spec(i as u64), EnqueueOptions::default())
            .await
            .unwrap();
        enqueued_at.push(Instant::now());
    }
    let claimed_at = waiter.await.unwrap();
    let mut ms: Vec<f64> = enqueued_at
        .iter()
        .zip(&claimed_at)
        .map(|(e, c)| c.saturating_duration_since(*e).as_secs_f64() * 1e3)
        .collect();
    ms.sort_by(f64::total_cmp);
    ms
}

/// A progress event's commit → read by a tail woken by its notification.
async fn sse_latency_ms(url: &DatabaseUrl, samples: usize) -> Vec<f64> {
    let q = Queue::connect(url, QueueOptions::default()).await.unwrap();
    let id = q
        .enqueue(spec(0), EnqueueOptions::default())
        .await
        .unwrap()
        .id;
    let job = q.claim("w").await.unwrap().unwrap();
    let mut wake = q.wake_ups(WakeTopic::Events).await.unwrap();
    let mut last = q
        .events_after(id, 0, 1000)
        .await
        .unwrap()
        .last()
        .unwrap()
        .id;
    let mut ms = Vec::new();
    for i in 0..samples {
        let writer = q.clone();
        let lease = job.lease();
        let sent = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(20)).await;
            writer
                .progress(
                    &lease,
                    &Progress {
                        episode: i as u32,
                        episodes: samples as u32,
                        best_reward: None,
                        payload: serde_json::Value::Null,
                    },
                )
                .await
                .unwrap();
            Instant::now()
        });
        loop {
            wake.wait(Duration::from_secs(5)).await;
            let evs = q.events_after(id, last, 1000).await.unwrap();
            if let Some(e) = evs.last() {
                last = e.id;
                break;
            }
        }
        let read = Instant::now();
        let committed = sent.await.unwrap();
        ms.push(read.saturating_duration_since(committed).as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    ms
}

/// SIGKILL of the lease holder → attempt 2 claimed by a worker trying every 0.5 s.
async fn recovery_s(url: &DatabaseUrl) -> f64 {
    let q = Queue::connect(
        url,
        QueueOptions {
            lease_s: 6.0,
            backoff_base_s: 0.0,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    q.enqueue(spec(1), EnqueueOptions::default()).await.unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut holder = Command::new(&exe)
        .env("QUEUE_BENCH_HOLD", url.to_url())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(holder.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut out, &mut line).unwrap();
    assert!(line.starts_with("HELD"), "the holder claimed: {line}");
    // Kill it 1.3 s after a heartbeat would be due, mid-lease.
    tokio::time::sleep(Duration::from_millis(3300)).await;
    holder.kill().unwrap();
    let killed = Instant::now();
    holder.wait().unwrap();
    loop {
        if let Some(job) = q.claim("rescuer").await.unwrap() {
            assert_eq!(job.attempt, 2);
            return killed.elapsed().as_secs_f64();
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

#[tokio::main]
async fn main() {
    if let (Ok(url), Ok(worker)) = (
        std::env::var("QUEUE_BENCH_CLAIM"),
        std::env::var("QUEUE_BENCH_WORKER"),
    ) {
        return claim_loop(&url, &worker).await;
    }
    if let Ok(url) = std::env::var("QUEUE_BENCH_HOLD") {
        return hold_lease(&url).await;
    }
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let jobs: u64 = args
        .iter()
        .position(|a| a == "--jobs")
        .and_then(|i| args.get(i + 1))
        .and_then(|n| n.parse().ok())
        .unwrap_or(if quick { 300 } else { 5000 });

    let (durable, _) = support::start_pg_server(true);
    let (fast, _) = support::start_pg_server(false);
    let backends = [
        Backend::Sqlite,
        Backend::Postgres {
            name: "PostgreSQL, default durability",
            server: durable,
        },
        Backend::Postgres {
            name: "PostgreSQL, fsync off",
            server: fast,
        },
    ];
    let mut keep = Vec::new();

    println!(
        "| backend | worker processes | jobs | claims/s (claim + fenced finish) | jobs claimed twice |"
    );
    println!("|---|---|---|---|---|");
    for backend in &backends {
        for workers in [1, 4, 8] {
            let url = backend.fresh(&mut keep).await;
            let (rate, doubles) = claims_per_s(&url, workers, jobs).await;
            println!(
                "| {} | {workers} | {jobs} | {rate:.0} | {doubles} |",
                backend.name()
            );
        }
    }

    println!();
    println!("| backend | wake-up | samples | p50 (ms) | p95 (ms) | max (ms) |");
    println!("|---|---|---|---|---|---|");
    let samples = if quick { 20 } else { 60 };
    for (backend, how) in [
        (&backends[0], "1 s poll (the worker default)"),
        (&backends[1], "LISTEN/NOTIFY (1 s poll as the fallback)"),
    ] {
        let url = backend.fresh(&mut keep).await;
        let ms = wake_latency_ms(&url, samples, Duration::from_secs(1)).await;
        println!(
            "| {} | {how} | {samples} | {:.1} | {:.1} | {:.1} |",
            backend.name(),
            percentile(&ms, 0.5),
            percentile(&ms, 0.95),
            ms[ms.len() - 1]
        );
    }

    println!();
    let url = backends[1].fresh(&mut keep).await;
    let ms = sse_latency_ms(&url, if quick { 50 } else { 200 }).await;
    println!(
        "SSE path on {} (progress commit -> tail woken and read): p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms over {} events",
        backends[1].name(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.95),
        ms[ms.len() - 1],
        ms.len()
    );

    println!();
    println!("| backend | recovery after SIGKILL (s): lease 6 s, claims every 0.5 s, backoff 0 |");
    println!("|---|---|");
    for backend in &backends[..2] {
        let mut runs = Vec::new();
        for _ in 0..if quick { 1 } else { 3 } {
            let url = backend.fresh(&mut keep).await;
            runs.push(format!("{:.2}", recovery_s(&url).await));
        }
        println!("| {} | {} |", backend.name(), runs.join(", "));
    }
}
