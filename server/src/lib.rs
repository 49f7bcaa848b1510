//! ropetrick server: the HTTP API over the `jobs` queue, SSE progress, OpenAPI, Prometheus
//! metrics and the embedded browser app.
//!
//! Modules: [`api`] (the `/api` handlers and their OpenAPI description), [`error`] (problem+json),
//! [`frontend`] (the embedded `frontend/` directory), [`telemetry`] (request metrics, tracing,
//! queue gauges). `ropetrick serve` calls [`serve`]; tests build [`app`] or [`Server`] directly.
//! The server never links the trainer: targets are validated with `pattern`, jobs are stored
//! with `jobs`, and worker processes do the training.

pub mod api;
pub mod error;
pub mod frontend;
pub mod studies;
pub mod telemetry;

use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderName, Request, StatusCode};
use tokio::sync::watch;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

pub use error::{ApiError, Problem};

/// The database file inside a data directory (shared with the worker processes).
pub fn db_path(data_dir: &Path) -> PathBuf {
    jobs::db_path(data_dir)
}

/// Settings of the server.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to listen on (default 127.0.0.1:8080; port 0 picks a free port).
    pub bind: SocketAddr,
    /// Data directory: `ropetrick.db` (unless `database_url` names another) and `artifacts/`.
    pub data_dir: PathBuf,
    /// The job queue (`--database-url`); `None` = `sqlite://<data_dir>/ropetrick.db`.
    pub database_url: Option<jobs::DatabaseUrl>,
    /// Where artifacts are read from (`--artifact-store`); `None` = `file://<data_dir>/artifacts`.
    pub artifact_store: Option<jobs::StoreUrl>,
    /// When set, every write (any method but GET/HEAD/OPTIONS) needs `Authorization: Bearer <token>`.
    pub api_token: Option<String>,
    /// Largest request body accepted (bytes); larger answers 413.
    pub max_body_bytes: usize,
    /// How often an SSE stream looks for new events.
    pub sse_poll: Duration,
    /// Queue tunables (lease, attempts, backoff).
    pub queue: jobs::QueueOptions,
}

impl ServerConfig {
    /// Defaults for `bind` and `data_dir`; the token comes from `ROPETRICK_API_TOKEN` when set
    /// and not empty.
    pub fn new(bind: SocketAddr, data_dir: PathBuf) -> Self {
        Self {
            bind,
            data_dir,
            api_token: std::env::var("ROPETRICK_API_TOKEN")
                .ok()
                .filter(|t| !t.is_empty()),
            max_body_bytes: 10 * 1024 * 1024,
            database_url: None,
            artifact_store: None,
            sse_poll: Duration::from_millis(100),
            queue: jobs::QueueOptions::default(),
        }
    }
}

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    /// The job queue.
    pub queue: jobs::Queue,
    /// Data directory (the default SQLite database and artifact store live in it).
    pub data_dir: PathBuf,
    /// The artifact store every download reads from (the data directory's `artifacts/` by
    /// default, an S3 bucket for many hosts): the API never reads artifact files itself.
    pub store: jobs::ArtifactStore,
    /// Bearer token required on writes, if any.
    pub api_token: Option<Arc<str>>,
    /// Largest request body.
    pub max_body_bytes: usize,
    /// SSE poll interval (on PostgreSQL a fallback: notifications wake the streams).
    pub sse_poll: Duration,
    /// Job ids of new events, from the database's notifications (PostgreSQL only).
    pub event_wakes: Option<tokio::sync::broadcast::Sender<i64>>,
    /// Flips to true when the server shuts down (ends SSE streams).
    pub shutdown: watch::Receiver<bool>,
    /// Prometheus exposition.
    pub metrics: telemetry::Metrics,
    /// Summaries of study children's results, by file.
    pub study_results: studies::ResultCache,
}

impl AppState {
    /// Opens the queue under `config.data_dir` (creating the directory) and builds the state.
    /// Returns the sender that ends SSE streams on shutdown.
    pub async fn open(config: &ServerConfig) -> anyhow::Result<(Self, watch::Sender<bool>)> {
        std::fs::create_dir_all(&config.data_dir).with_context(|| {
            format!("creating the data directory {}", config.data_dir.display())
        })?;
        let url = config
            .database_url
            .clone()
            .unwrap_or_else(|| jobs::DatabaseUrl::default_for(&config.data_dir));
        let queue = jobs::Queue::connect(&url, config.queue.clone())
            .await
            .with_context(|| format!("opening the job database {}", url.redacted()))?;
        let store_url = config
            .artifact_store
            .clone()
            .unwrap_or_else(|| jobs::StoreUrl::default_for(&config.data_dir));
        let store = jobs::ArtifactStore::open(&store_url)
            .with_context(|| format!("opening the artifact store {store_url}"))?;
        store
            .check()
            .await
            .with_context(|| format!("reaching the artifact store {store_url}"))?;
        let (tx, rx) = watch::channel(false);
        let event_wakes = forward_event_wakes(&queue, rx.clone()).await?;
        Ok((
            Self {
                queue,
                data_dir: config.data_dir.clone(),
                store,
                api_token: config.api_token.as_deref().map(Arc::from),
                max_body_bytes: config.max_body_bytes,
                sse_poll: config.sse_poll,
                event_wakes,
                shutdown: rx,
                metrics: telemetry::Metrics::global(),
                study_results: studies::ResultCache::default(),
            },
            tx,
        ))
    }
}

/// On PostgreSQL: one listening connection whose notifications (the job id of every new event)
/// are broadcast to the SSE streams, until shutdown. `None` on SQLite, whose streams poll.
async fn forward_event_wakes(
    queue: &jobs::Queue,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<Option<tokio::sync::broadcast::Sender<i64>>> {
    let mut wakes = queue
        .wake_ups(jobs::WakeTopic::Events)
        .await
        .context("listening for the database's event notifications")?;
    if !wakes.notifies() {
        return Ok(None);
    }
    let (tx, _) = tokio::sync::broadcast::channel(1024);
    let sender = tx.clone();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                woken = wakes.wait(Duration::from_secs(30)) => {
                    if let Some(job_id) = woken {
                        let _ = sender.send(job_id);
                    }
                }
                _ = shutdown.changed() => return,
            }
        }
    });
    Ok(Some(tx))
}

/// The whole application: `/api/...`, health, metrics, OpenAPI and the frontend at `/`.
pub fn app(state: AppState) -> Router {
    let request_id = HeaderName::from_static("x-request-id");
    let (api, _openapi) = api::router().split_for_parts();
    Router::new()
        .merge(api)
        .merge(api::service_routes())
        .fallback(frontend::serve_frontend)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            api::require_token,
        ))
        .layer(DefaultBodyLimit::disable())
        .layer(RequestBodyLimitLayer::new(state.max_body_bytes))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            Duration::from_secs(60),
        ))
        // Outside the limit and timeout layers, so their 413/408 become problems too.
        .layer(axum::middleware::map_response(error::problem_for_plain_errors))
        .layer(axum::middleware::from_fn(telemetry::track_request))
        .layer(PropagateRequestIdLayer::new(request_id.clone()))
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
                let id = req
                    .headers()
                    .get("x-request-id")
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or("-");
                tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %id)
            }),
        )
        .layer(SetRequestIdLayer::new(request_id, MakeRequestUuid))
        .with_state(state)
}

/// A bound, not yet running server (lets callers learn the port before serving).
pub struct Server {
    listener: tokio::net::TcpListener,
    state: AppState,
    stop_streams: watch::Sender<bool>,
}

impl Server {
    /// Opens the database and binds the address.
    pub async fn bind(config: ServerConfig) -> anyhow::Result<Self> {
        let (state, stop_streams) = AppState::open(&config).await?;
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .with_context(|| format!("binding {}", config.bind))?;
        Ok(Self {
            listener,
            state,
            stop_streams,
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// The shared state (for tests that look into the queue).
    pub fn state(&self) -> &AppState {
        &self.state
    }

    /// Serves until `shutdown` completes, then ends SSE streams and drains open requests.
    pub async fn run(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let addr = self.local_addr()?;
        tracing::info!(%addr, data_dir = %self.state.data_dir.display(),
            database = self.state.queue.backend().as_str(),
            auth = self.state.api_token.is_some(), "ropetrick server listening");
        let reaper = tokio::spawn(reap_loop(
            self.state.queue.clone(),
            self.state.shutdown.clone(),
        ));
        let stop_streams = self.stop_streams;
        let queue = self.state.queue.clone();
        let app = app(self.state);
        axum::serve(self.listener, app)
            .with_graceful_shutdown(async move {
                shutdown.await;
                tracing::info!("shutting down: closing event streams, finishing requests");
                let _ = stop_streams.send(true);
            })
            .await
            .context("serving HTTP")?;
        reaper.abort();
        queue.close().await;
        Ok(())
    }
}

/// Recovers expired leases now and then, so jobs of dead workers come back (or fail after
/// their attempts) even while no worker is claiming.
async fn reap_loop(queue: jobs::Queue, mut shutdown: watch::Receiver<bool>) {
    let every = Duration::from_secs_f64((queue.options().lease_s / 2.0).clamp(0.5, 30.0));
    loop {
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = shutdown.changed() => return,
        }
        if let Err(e) = queue.reap_expired().await {
            tracing::warn!(error = %e, "could not recover expired leases");
        }
    }
}

/// Runs the server on `config` until `shutdown` completes.
pub async fn serve(
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    Server::bind(config).await?.run(shutdown).await
}

/// Completes on SIGTERM or Ctrl-C (for binaries that have no signal handling of their own).
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::warn!(error = %e, "cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}
