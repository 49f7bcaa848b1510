//! `ropetrick serve`: the HTTP API and frontend (the `server` crate) plus `--workers N` child
//! `ropetrick-learn worker` processes (the same as `ropetrick worker`) on the same data directory. A worker that dies is restarted
//! (with a growing pause if it keeps dying at once); SIGTERM or Ctrl-C stops the server
//! gracefully and sends SIGTERM to each worker, which checkpoints and gives its job back.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use tokio::process::{Child, Command};
use tokio::sync::watch;
use tracing::{info, warn};

use jobs::tuning::WorkerTuning;

/// How long a worker gets to checkpoint and give its job back before it is killed.
const WORKER_STOP_GRACE: Duration = Duration::from_secs(60);
/// A worker that ran at least this long before dying is restarted at once.
const HEALTHY_RUN: Duration = Duration::from_secs(10);
const MAX_RESTART_PAUSE: Duration = Duration::from_secs(30);

/// Arguments of `ropetrick serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free one; the address is logged).
    #[arg(long, default_value = "127.0.0.1:8080", env = "ROPETRICK_BIND")]
    bind: SocketAddr,
    /// Data directory: the SQLite database (unless --database-url names another) and the artifacts.
    #[arg(long, default_value = "./ropetrick-data", env = "ROPETRICK_DATA_DIR")]
    data_dir: PathBuf,
    /// The job queue: sqlite://PATH or postgres://USER@HOST:PORT/DATABASE (default:
    /// sqlite://<data-dir>/ropetrick.db). Several `serve --workers 0` API nodes and workers on
    /// other hosts may share one PostgreSQL database.
    #[arg(long, env = "ROPETRICK_DATABASE_URL", value_parser = parse_database_url)]
    database_url: Option<jobs::DatabaseUrl>,
    /// Where artifacts and checkpoints are published: file:///DIR or s3://BUCKET/PREFIX (S3
    /// endpoint and credentials from the AWS_* variables, e.g. AWS_ENDPOINT_URL for a local
    /// server). Default: file://<data-dir>/artifacts.
    #[arg(long, env = "ROPETRICK_ARTIFACT_STORE", value_parser = parse_artifact_store)]
    artifact_store: Option<jobs::StoreUrl>,
    /// Number of worker processes to run and supervise (0 = none, e.g. when workers run elsewhere).
    #[arg(long, default_value_t = 1, env = "ROPETRICK_WORKERS")]
    workers: usize,
    #[command(flatten)]
    tuning: WorkerTuning,
}

/// Runs `ropetrick serve`.
pub fn run(args: ServeArgs) -> Result<()> {
    args.tuning.validate().map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(&args.data_dir)
        .with_context(|| format!("creating the data directory {}", args.data_dir.display()))?;
    // Workers are `ropetrick-learn worker` processes: this process never loads libtorch.
    let exe = if args.workers > 0 {
        crate::learn::executable()?
    } else {
        PathBuf::new()
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(serve(args, exe))
}

async fn serve(args: ServeArgs, exe: PathBuf) -> Result<()> {
    let (stop_tx, stop_rx) = watch::channel(false);
    let stop_tx = std::sync::Arc::new(stop_tx);
    let on_signal = stop_tx.clone();
    tokio::spawn(async move {
        wait_for_signal().await;
        info!("shutting down: stopping the server and the workers");
        let _ = on_signal.send(true);
    });

    let mut config = server::ServerConfig::new(args.bind, args.data_dir.clone());
    config.database_url = args.database_url.clone();
    config.artifact_store = args.artifact_store.clone();
    // The server recovers expired leases too: with the workers' lease and backoff.
    config.queue.lease_s = args.tuning.lease_s as f64;
    config.queue.backoff_base_s = args.tuning.retry_backoff_s;
    let mut server_stop = stop_rx.clone();
    let server = tokio::spawn(server::serve(config, async move {
        let _ = server_stop.wait_for(|stop| *stop).await;
    }));

    let mut worker_args = vec![
        "worker".to_string(),
        format!("--data-dir={}", args.data_dir.display()),
        format!("--parent-pid={}", std::process::id()),
    ];
    worker_args.extend(args.tuning.to_args());
    // The queue URL goes to the workers through their environment, not their command line,
    // which every user of the host can read (`ps`): it may hold a password.
    let mut worker_env: Vec<(String, String)> = args
        .database_url
        .iter()
        .map(|url| ("ROPETRICK_DATABASE_URL".to_string(), url.to_url()))
        .collect();
    if let Some(store) = &args.artifact_store {
        worker_env.push(("ROPETRICK_ARTIFACT_STORE".to_string(), store.to_string()));
    }
    let supervisors: Vec<_> = (0..args.workers)
        .map(|index| {
            tokio::spawn(supervise_worker(
                index,
                exe.clone(),
                worker_args.clone(),
                worker_env.clone(),
                stop_rx.clone(),
            ))
        })
        .collect();

    // The server ends on the stop signal, or on its own with an error (the port is taken, the
    // database cannot be opened): either way the workers are stopped before we return.
    let served = server.await;
    let _ = stop_tx.send(true);
    for supervisor in supervisors {
        let _ = supervisor.await;
    }
    served
        .context("the server task panicked")?
        .context("the HTTP server failed")?;
    Ok(())
}

fn parse_database_url(s: &str) -> Result<jobs::DatabaseUrl, String> {
    s.parse().map_err(|e: jobs::QueueError| e.to_string())
}

fn parse_artifact_store(s: &str) -> Result<jobs::StoreUrl, String> {
    s.parse().map_err(|e: jobs::StoreError| e.to_string())
}

/// Keeps worker number `index` running until `stop`; then stops it with SIGTERM.
async fn supervise_worker(
    index: usize,
    exe: PathBuf,
    args: Vec<String>,
    env: Vec<(String, String)>,
    mut stop: watch::Receiver<bool>,
) {
    let mut pause = Duration::from_secs(1);
    while !*stop.borrow() {
        let started = Instant::now();
        let mut child = match spawn_worker(&exe, &args, &env) {
            Ok(child) => child,
            Err(error) => {
                warn!(worker = index, %error, "could not start a worker");
                if wait_or_stop(&mut stop, pause).await {
                    return;
                }
                pause = (pause * 2).min(MAX_RESTART_PAUSE);
                continue;
            }
        };
        info!(worker = index, pid = child.id(), "worker started");
        let exited = tokio::select! {
            status = child.wait() => Some(status),
            _ = stop.wait_for(|s| *s) => None,
        };
        let Some(status) = exited else {
            stop_worker(index, &mut child).await;
            return;
        };
        warn!(worker = index, ?status, "worker exited; restarting it");
        pause = if started.elapsed() >= HEALTHY_RUN {
            Duration::from_secs(1)
        } else {
            (pause * 2).min(MAX_RESTART_PAUSE)
        };
        if wait_or_stop(&mut stop, pause).await {
            return;
        }
    }
}

fn spawn_worker(exe: &Path, args: &[String], env: &[(String, String)]) -> std::io::Result<Child> {
    Command::new(exe)
        .args(args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
}

/// SIGTERM, then up to [`WORKER_STOP_GRACE`] for the checkpoint, then SIGKILL.
async fn stop_worker(index: usize, child: &mut Child) {
    if let Some(pid) = child.id() {
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
    }
    match tokio::time::timeout(WORKER_STOP_GRACE, child.wait()).await {
        Ok(status) => info!(worker = index, ?status, "worker stopped"),
        Err(_) => {
            warn!(worker = index, "worker did not stop in time; killing it");
            let _ = child.kill().await;
        }
    }
}

/// Sleeps `pause`; true when `stop` came first.
async fn wait_or_stop(stop: &mut watch::Receiver<bool>, pause: Duration) -> bool {
    let stopped = tokio::select! {
        _ = tokio::time::sleep(pause) => false,
        _ = stop.wait_for(|s| *s) => true,
    };
    stopped || *stop.borrow()
}

async fn wait_for_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    let mut terminate = signal(SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async { match terminate.as_mut() { Some(s) => { s.recv().await; } None => std::future::pending::<()>().await } } => {}
    }
}
