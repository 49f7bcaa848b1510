//! `ropetrick worker --data-dir D [--database-url URL] [--artifact-store URL]`: one worker
//! process against the data directory's SQLite database and artifacts, or against any queue
//! database (PostgreSQL) and artifact store (S3) for many hosts.
//! SIGTERM or Ctrl-C stops it after the current episode: the job is checkpointed and given
//! back. Started by `ropetrick serve`, it also stops when its parent goes away.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use jobs::tuning::WorkerTuning;
use tokio::sync::watch;
use tracing::info;
use worker::{WorkerConfig, run_worker};

/// Arguments of `ropetrick worker`.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    /// Data directory shared with the server (database and artifacts).
    #[arg(long, default_value = "./ropetrick-data", env = "ROPETRICK_DATA_DIR")]
    data_dir: PathBuf,
    /// The job queue: sqlite://PATH or postgres://USER@HOST:PORT/DATABASE (default:
    /// sqlite://<data-dir>/ropetrick.db).
    #[arg(long, env = "ROPETRICK_DATABASE_URL", value_parser = parse_database_url)]
    database_url: Option<jobs::DatabaseUrl>,
    /// Where artifacts and checkpoints are published: file:///DIR or s3://BUCKET/PREFIX (S3
    /// endpoint and credentials from the AWS_* variables, e.g. AWS_ENDPOINT_URL for a local
    /// server). Default: file://<data-dir>/artifacts.
    #[arg(long, env = "ROPETRICK_ARTIFACT_STORE", value_parser = parse_artifact_store)]
    artifact_store: Option<jobs::StoreUrl>,
    /// Pretrained weights for `training.init: "pretrained"` jobs: a directory written by
    /// `ropetrick pretrain` (default: the weights shipped in this binary).
    #[arg(long, value_name = "DIR", env = "ROPETRICK_PRETRAINED")]
    pretrained: Option<PathBuf>,
    /// Worker id recorded with each claim (default: worker-<pid>-<start ms>).
    #[arg(long)]
    worker_id: Option<String>,
    #[command(flatten)]
    tuning: WorkerTuning,
    /// Stop (as on SIGTERM) when this process is no longer our parent (set by `serve`).
    #[arg(long, hide = true)]
    parent_pid: Option<i32>,
}

/// Runs `ropetrick worker`.
pub fn run(args: WorkerArgs) -> Result<()> {
    args.tuning.validate().map_err(anyhow::Error::msg)?;
    let mut config = WorkerConfig::new(args.data_dir);
    config.database_url = args.database_url;
    config.artifact_store = args.artifact_store;
    if let Some(id) = args.worker_id {
        config.worker_id = id;
    }
    config.lease = Duration::from_secs(args.tuning.lease_s);
    config.checkpoint_every = Duration::from_secs(args.tuning.checkpoint_every_s);
    config.retry_backoff = Duration::from_secs_f64(args.tuning.retry_backoff_s);
    config.poll_interval = Duration::from_millis(args.tuning.poll_ms.max(10));
    config.torch_threads = args.tuning.torch_threads;
    config.pretrained = worker::load_pretrained(args.pretrained.as_deref())?;
    let parent_pid = args.parent_pid;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let (stop_tx, stop_rx) = watch::channel(false);
        tokio::spawn(async move {
            wait_for_stop(parent_pid).await;
            info!("stop requested: finishing the current episode");
            let _ = stop_tx.send(true);
        });
        run_worker(config, stop_rx).await
    })
}

fn parse_database_url(s: &str) -> Result<jobs::DatabaseUrl, String> {
    s.parse().map_err(|e: jobs::QueueError| e.to_string())
}

fn parse_artifact_store(s: &str) -> Result<jobs::StoreUrl, String> {
    s.parse().map_err(|e: jobs::StoreError| e.to_string())
}

/// Resolves on SIGTERM, Ctrl-C, or (with `parent_pid`) when the parent process is gone.
async fn wait_for_stop(parent_pid: Option<i32>) {
    use tokio::signal::unix::{SignalKind, signal};
    let mut terminate = signal(SignalKind::terminate()).ok();
    let parent_gone = async move {
        match parent_pid {
            Some(pid) => loop {
                tokio::time::sleep(Duration::from_millis(500)).await;
                if nix::unistd::getppid().as_raw() != pid {
                    break;
                }
            },
            None => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async { match terminate.as_mut() { Some(s) => { s.recv().await; } None => std::future::pending::<()>().await } } => {}
        _ = parent_gone => {}
    }
}
