//! `ropetrick worker --data-dir D`: one worker process against the data directory's database.
//! SIGTERM or Ctrl-C stops it after the current episode: the job is checkpointed and given
//! back. Started by `ropetrick serve`, it also stops when its parent goes away.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use tokio::sync::watch;
use tracing::info;
use worker::{WorkerConfig, run_worker};

/// Worker settings that `ropetrick serve` passes on to its workers.
#[derive(Debug, Clone, Args)]
pub struct WorkerTuning {
    /// Lease length in seconds: a worker that stops heartbeating loses its job after this.
    #[arg(long, default_value_t = 60, env = "ROPETRICK_LEASE_S")]
    pub lease_s: u64,
    /// Pause before re-running a job whose worker vanished: this many seconds · 2^(attempt−1).
    #[arg(long, default_value_t = 5.0, env = "ROPETRICK_RETRY_BACKOFF_S")]
    pub retry_backoff_s: f64,
    /// Save a checkpoint at least this often (seconds of wall time).
    #[arg(long, default_value_t = 180, env = "ROPETRICK_CHECKPOINT_EVERY_S")]
    pub checkpoint_every_s: u64,
    /// Wait between claim attempts while the queue is empty (milliseconds).
    #[arg(long, default_value_t = 500, env = "ROPETRICK_POLL_MS")]
    pub poll_ms: u64,
    /// libtorch intra-op threads per worker (default: libtorch's, one per core).
    #[arg(long, env = "ROPETRICK_TORCH_THREADS")]
    pub torch_threads: Option<usize>,
}

impl WorkerTuning {
    /// Refuses settings no worker can run with, naming the flag.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=86_400.0).contains(&self.retry_backoff_s) {
            bail!(
                "--retry-backoff-s must be between 0 and 86400 seconds, got {}",
                self.retry_backoff_s
            );
        }
        if self.lease_s == 0 {
            bail!("--lease-s must be at least 1 second");
        }
        if self.torch_threads == Some(0) {
            bail!("--torch-threads must be at least 1");
        }
        Ok(())
    }

    /// The same settings as command-line arguments, for a child `ropetrick worker`.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = vec![
            format!("--lease-s={}", self.lease_s),
            format!("--checkpoint-every-s={}", self.checkpoint_every_s),
            format!("--retry-backoff-s={}", self.retry_backoff_s),
            format!("--poll-ms={}", self.poll_ms),
        ];
        if let Some(threads) = self.torch_threads {
            args.push(format!("--torch-threads={threads}"));
        }
        args
    }
}

/// Arguments of `ropetrick worker`.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    /// Data directory shared with the server (database and artifacts).
    #[arg(long, default_value = "./ropetrick-data", env = "ROPETRICK_DATA_DIR")]
    data_dir: PathBuf,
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
    args.tuning.validate()?;
    let mut config = WorkerConfig::new(args.data_dir);
    if let Some(id) = args.worker_id {
        config.worker_id = id;
    }
    config.lease = Duration::from_secs(args.tuning.lease_s);
    config.checkpoint_every = Duration::from_secs(args.tuning.checkpoint_every_s);
    config.retry_backoff = Duration::from_secs_f64(args.tuning.retry_backoff_s);
    config.poll_interval = Duration::from_millis(args.tuning.poll_ms.max(10));
    config.torch_threads = args.tuning.torch_threads;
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
