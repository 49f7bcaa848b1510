//! The worker settings that `ropetrick serve` and `ropetrick worker` share (lease, retry
//! backoff, checkpoint cadence, polling, libtorch threads), as command-line flags: the server
//! recovers expired leases with the same lease and backoff its workers use. Behind the `cli`
//! feature, so only the executables pull in clap.

use clap::Args;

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
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=86_400.0).contains(&self.retry_backoff_s) {
            return Err(format!(
                "--retry-backoff-s must be between 0 and 86400 seconds, got {}",
                self.retry_backoff_s
            ));
        }
        if self.lease_s == 0 {
            return Err("--lease-s must be at least 1 second".into());
        }
        if self.torch_threads == Some(0) {
            return Err("--torch-threads must be at least 1".into());
        }
        Ok(())
    }

    /// The same settings as command-line arguments, for a child worker process.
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
