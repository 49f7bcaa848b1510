//! `ropetrick train --spec JOB.json --out DIR`: train one job spec offline with a progress bar,
//! writing the same artifacts a job writes (result.json, reward.csv, path.gcode, pattern.svg,
//! checkpoint/). With `--resume` a checkpoint already in DIR is continued.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use jobs::JobSpec;
use trainer::Trainer;
use worker::artifacts::{ArtifactContext, CHECKPOINT_DIR, write_artifacts};

use crate::io;

/// Arguments of `ropetrick train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The job spec (the same JSON as `POST /api/jobs`).
    #[arg(long, value_name = "JOB.json")]
    spec: PathBuf,
    /// Output directory for the artifacts.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// libtorch intra-op threads (default: libtorch's, one per core).
    #[arg(long, env = "ROPETRICK_TORCH_THREADS")]
    torch_threads: Option<usize>,
    /// Save a checkpoint at least this often (seconds of wall time), and at the end.
    #[arg(long, default_value_t = 180)]
    checkpoint_every_s: u64,
    /// Continue from DIR/checkpoint if it exists.
    #[arg(long)]
    resume: bool,
}

/// Runs `ropetrick train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let text = io::read_text(&args.spec)?;
    let spec = JobSpec::from_json(&text)
        .and_then(JobSpec::normalised)
        .map_err(|e| anyhow!("{}: field `{}`: {}", args.spec.display(), e.field, e.reason))?;
    let mut config = worker::convert(&spec).with_context(|| args.spec.display().to_string())?;
    config.torch_threads = args.torch_threads;
    let episodes = config.episodes;
    let checkpoint_dir = args.out.join(CHECKPOINT_DIR);

    let started = Instant::now();
    eprintln!("ropetrick: stabilising the thread and building the learner...");
    let mut trainer = if args.resume && checkpoint_dir.is_dir() {
        let trainer = Trainer::load_checkpoint(config, &checkpoint_dir)
            .with_context(|| format!("resuming from {}", checkpoint_dir.display()))?;
        eprintln!("ropetrick: resumed at episode {}", trainer.episodes_done());
        trainer
    } else {
        Trainer::new(config).context("setting up the training")?
    };

    let bar = ProgressBar::new(episodes as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} episode {pos}/{len} [{bar:30}] {elapsed} ({eta} left) {msg}",
        )
        .expect("a valid progress template")
        .progress_chars("=> "),
    );
    bar.set_position(trainer.episodes_done() as u64);
    bar.enable_steady_tick(Duration::from_millis(250));
    let checkpoint_every = Duration::from_secs(args.checkpoint_every_s);
    let mut last_checkpoint = Instant::now();
    while trainer.episodes_done() < episodes {
        let report = trainer
            .run_episode()
            .with_context(|| format!("training episode {}", trainer.episodes_done() + 1))?;
        bar.set_position(trainer.episodes_done() as u64);
        bar.set_message(format!(
            "return {:.3e} best {:.3e}",
            report.episode_return, report.best_return
        ));
        if last_checkpoint.elapsed() >= checkpoint_every {
            trainer.save_checkpoint(&checkpoint_dir)?;
            last_checkpoint = Instant::now();
        }
    }
    bar.finish_and_clear();
    eprintln!("ropetrick: evaluating the policy and the baselines...");
    let outcome = trainer
        .finish()
        .context("evaluating the learned policy and the baselines")?;
    trainer.save_checkpoint(&checkpoint_dir)?;
    let context = ArtifactContext {
        spec: &spec,
        job_id: None,
    };
    write_artifacts(&outcome, &context, &args.out)?;

    let policy = &outcome.policy.metrics;
    eprintln!(
        "ropetrick: {} episodes in {:.0} s; policy mean deviation {:.3} mm",
        outcome.episodes_done,
        started.elapsed().as_secs_f64(),
        policy.mean_deviation_m * 1e3
    );
    for baseline in &outcome.baselines {
        eprintln!(
            "ropetrick: baseline {}: mean deviation {:.3} mm",
            baseline.name,
            baseline.metrics.mean_deviation_m * 1e3
        );
    }
    eprintln!("ropetrick: artifacts in {}", args.out.display());
    Ok(())
}
