//! Load benchmark of the HTTP service (BENCHMARKS.md "## Service"): 64 concurrent clients on
//! `GET /api/jobs/{id}` and on `POST /api/jobs`, throughput and p50/p99 latency, and the delay
//! from a progress write (`Queue::progress`, as a worker does it) to its SSE event at a client.
//! Server and clients share this process and the machine's cores; a background task writes
//! progress events at a steady rate throughout, standing in for training workers' writes.
//!
//! Run: `cargo bench -p server --bench service_load` (env LOAD_REQUESTS per client, default 50).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use jobs::Progress;
use serde_json::{Value, json};
use server::{Server, ServerConfig};

const CLIENTS: usize = 64;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let idx = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

fn report(name: &str, mut lat_s: Vec<f64>, wall_s: f64) {
    lat_s.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{name}: {} requests, {CLIENTS} clients, {:.0} req/s, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        lat_s.len(),
        lat_s.len() as f64 / wall_s,
        percentile(&lat_s, 0.50) * 1e3,
        percentile(&lat_s, 0.99) * 1e3,
        lat_s.last().copied().unwrap_or(0.0) * 1e3,
    );
}

async fn run_clients<F, Fut>(per_client: usize, make: F) -> (Vec<f64>, f64)
where
    F: Fn(reqwest::Client, usize) -> Fut + Send + Sync + 'static + Clone,
    Fut: std::future::Future<Output = reqwest::StatusCode> + Send,
{
    let start = Instant::now();
    let mut handles = vec![];
    for c in 0..CLIENTS {
        let make = make.clone();
        handles.push(tokio::spawn(async move {
            let http = reqwest::Client::new();
            let mut lat = Vec::with_capacity(per_client);
            for i in 0..per_client {
                let t = Instant::now();
                let status = make(http.clone(), c * per_client + i).await;
                assert!(status.is_success(), "request failed: {status}");
                lat.push(t.elapsed().as_secs_f64());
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

#[tokio::main]
async fn main() {
    let per_client: usize = std::env::var("LOAD_REQUESTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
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

    // A running job whose "worker" writes a progress event every 50 ms during the whole run.
    let http = reqwest::Client::new();
    let spec = json!({"target": {"preset": "line"}, "training": {"episodes": 100000}});
    let job: Value = http
        .post(format!("{base}/api/jobs"))
        .json(&spec)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let job_id = job["id"].as_i64().unwrap();
    let claimed = queue.claim("bench-worker").await.unwrap().unwrap();
    let lease = claimed.lease();
    let writing = Arc::new(AtomicBool::new(true));
    let writer = {
        let (queue, lease, writing) = (queue.clone(), lease.clone(), writing.clone());
        tokio::spawn(async move {
            let mut episode = 0;
            while writing.load(Ordering::Relaxed) {
                episode += 1;
                queue
                    .progress(
                        &lease,
                        &Progress {
                            episode,
                            episodes: 100_000,
                            best_reward: Some(-1.0),
                            payload: json!({"episode_return": -1.0}),
                        },
                    )
                    .await
                    .unwrap();
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };

    let get_url = Arc::new(format!("{base}/api/jobs/{job_id}"));
    let (lat, wall) = run_clients(per_client, move |http, _| {
        let url = get_url.clone();
        async move { http.get(url.as_str()).send().await.unwrap().status() }
    })
    .await;
    report("GET /api/jobs/{id}", lat, wall);

    let post_url = Arc::new(format!("{base}/api/jobs"));
    let (lat, wall) = run_clients(per_client, move |http, n| {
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
    writing.store(false, Ordering::Relaxed);
    writer.await.unwrap();

    // Progress write -> SSE event delay, on a second running job.
    let job2: Value = http
        .post(format!("{base}/api/jobs"))
        .json(&spec)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let job2_id = job2["id"].as_i64().unwrap();
    let claimed2 = loop {
        let c = queue.claim("bench-worker-2").await.unwrap().unwrap();
        if c.id == job2_id {
            break c;
        }
        queue.finish_succeeded(&c.lease()).await.unwrap();
    };
    let mut resp = http
        .get(format!("{base}/api/jobs/{job2_id}/events"))
        .send()
        .await
        .unwrap();
    let mut buf = String::new();
    // Drain the initial state events.
    let mut seen_running = false;
    while !seen_running {
        let chunk = resp.chunk().await.unwrap().unwrap();
        buf.push_str(&String::from_utf8_lossy(&chunk));
        seen_running = buf.contains("\"running\"");
    }
    buf.clear();
    let samples = 100;
    let mut delays = vec![];
    for episode in 1..=samples {
        let t = Instant::now();
        queue
            .progress(
                &claimed2.lease(),
                &Progress {
                    episode,
                    episodes: samples,
                    best_reward: None,
                    payload: Value::Null,
                },
            )
            .await
            .unwrap();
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
        "progress write -> SSE event: {samples} events, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (SSE poll interval 100 ms)",
        percentile(&delays, 0.5) * 1e3,
        percentile(&delays, 0.99) * 1e3,
        delays.last().unwrap() * 1e3
    );
    drop(resp);
    let _ = stop_tx.send(());
    serving.await.unwrap().unwrap();
}
