//! Prometheus metrics: per-request counts and latencies (by method, matched route and status),
//! and queue gauges read from the database at scrape time (jobs per state, age of the oldest
//! queued job), since the workers are other processes.

use std::sync::OnceLock;
use std::time::Instant;

use axum::extract::Request;
use axum::middleware::Next;
use axum::response::Response;
use metrics_exporter_prometheus::{PrometheusBuilder, PrometheusHandle};

/// Handle on the process-wide Prometheus recorder.
#[derive(Clone)]
pub struct Metrics {
    handle: PrometheusHandle,
}

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

impl Metrics {
    /// The process-wide recorder, installed on first use (a process has one global recorder;
    /// several apps in one test process share it).
    pub fn global() -> Self {
        let handle = HANDLE
            .get_or_init(|| {
                let recorder = PrometheusBuilder::new()
                    .set_buckets(&[
                        0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5,
                        5.0, 10.0,
                    ])
                    .expect("static bucket list is not empty")
                    .build_recorder();
                let handle = recorder.handle();
                if metrics::set_global_recorder(recorder).is_err() {
                    tracing::warn!(
                        "another metrics recorder is installed; /metrics shows only queue gauges"
                    );
                }
                handle
            })
            .clone();
        Self { handle }
    }

    /// Sets the queue gauges from the database and renders the exposition text.
    pub async fn render(&self, queue: &jobs::Queue) -> Result<String, jobs::QueueError> {
        for (state, n) in queue.counts_by_state().await? {
            metrics::gauge!("ropetrick_jobs", "state" => state.as_str()).set(n as f64);
        }
        let age = queue.oldest_queued_age_s().await?.unwrap_or(0.0);
        metrics::gauge!("ropetrick_oldest_queued_job_age_seconds").set(age);
        Ok(self.handle.render())
    }
}

/// Middleware: counts each request and records its latency under its route template.
pub async fn track_request(req: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = req.method().to_string();
    let route = route_label(req.uri().path());
    let resp = next.run(req).await;
    let status = resp.status().as_u16().to_string();
    let labels = [("method", method), ("route", route), ("status", status)];
    metrics::counter!("ropetrick_http_requests_total", &labels).increment(1);
    metrics::histogram!("ropetrick_http_request_duration_seconds", &labels)
        .record(start.elapsed().as_secs_f64());
    resp
}

/// The route template of a path (`/api/jobs/7/events` → `/api/jobs/{id}/events`), or
/// `unmatched` / `static`, so that label values stay few whatever clients send. (This layer
/// runs outside the router, where axum's `MatchedPath` is not yet known.)
pub fn route_label(path: &str) -> String {
    if !path.starts_with("/api/") && !KNOWN_ROUTES.contains(&path) {
        return "static".to_string();
    }
    let template: Vec<&str> = path
        .split('/')
        .map(|seg| {
            if !seg.is_empty() && seg.bytes().all(|b| b.is_ascii_digit()) {
                "{id}"
            } else {
                seg
            }
        })
        .collect();
    let template = template.join("/");
    if KNOWN_ROUTES.contains(&template.as_str()) {
        template
    } else {
        "unmatched".to_string()
    }
}

const KNOWN_ROUTES: &[&str] = &[
    "/api/jobs",
    "/api/jobs/{id}",
    "/api/jobs/{id}/events",
    "/api/jobs/{id}/cancel",
    "/api/jobs/{id}/result",
    "/api/jobs/{id}/gcode",
    "/api/jobs/{id}/pattern.svg",
    "/api/jobs/{id}/policy",
    "/api/presets",
    "/api/targets/preview",
    "/api/openapi.json",
    "/healthz",
    "/readyz",
    "/metrics",
];
