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
    /// Pretrained weights for `training.init: "pretrained"`: a directory written by
    /// `ropetrick pretrain` (default: the weights shipped in this binary).
    #[arg(long, value_name = "DIR", env = "ROPETRICK_PRETRAINED")]
    pretrained: Option<PathBuf>,
}

/// A progress bar over `len` `unit`s, at `done` already, ticking while a step runs.
pub fn progress_bar(unit: &str, len: usize, done: usize) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {unit} {{pos}}/{{len}} [{{bar:30}}] {{elapsed}} ({{eta}} left) {{msg}}"
        ))
        .expect("a valid progress template")
        .progress_chars("=> "),
    );
    bar.set_position(done as u64);
    bar.enable_steady_tick(Duration::from_millis(250));
    bar
}

/// Runs `ropetrick train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.spec)
        .with_context(|| format!("reading {}", args.spec.display()))?;
    let spec = JobSpec::from_json(&text)
        .and_then(JobSpec::normalised)
        .map_err(|e| anyhow!("{}: field `{}`: {}", args.spec.display(), e.field, e.reason))?;
    let mut config = worker::convert(&spec).with_context(|| args.spec.display().to_string())?;
    config.torch_threads = args.torch_threads;
    let total_steps = config.total_steps();
    let checkpoint_dir = args.out.join(CHECKPOINT_DIR);

    let writers = worker::load_pretrained(args.pretrained.as_deref())?;
    for warning in worker::printability_of(&spec)
        .map(|advice| advice.warnings)
        .unwrap_or_default()
    {
        eprintln!("ropetrick: warning: {}", warning.message);
    }
    // the writer for the job's height
    let pretrained = writers
        .as_deref()
        .and_then(|w| w.for_height(config.env.height_m));
    let started = Instant::now();
    eprintln!("ropetrick: stabilising the thread and building the learner...");
    let mut trainer = if args.resume && checkpoint_dir.is_dir() {
        let trainer = Trainer::load_checkpoint_with_pretrained(config, &checkpoint_dir, pretrained)
            .with_context(|| format!("resuming from {}", checkpoint_dir.display()))?;
        eprintln!("ropetrick: resumed at step {}", trainer.steps_done());
        trainer
    } else {
        Trainer::with_pretrained_and_first_look(config, pretrained, &mut |first| {
            eprintln!(
                "ropetrick: zero-shot first look (best of {} of {} prints) in {:.1} s: composite {:.3} mm",
                first.prints,
                first.of,
                started.elapsed().as_secs_f64(),
                first.rollout.metrics.composite_score_m * 1e3
            );
        })
        .context("setting up the training")?
    };
    if let Some(zero_shot) = trainer.zero_shot() {
        let m = &zero_shot.metrics;
        eprintln!(
            "ropetrick: zero-shot (pretrained writer, best of all its prints) in {:.1} s: composite {:.3} mm (mean deviation {:.3} mm, Hausdorff {:.3} mm, curvature error {:.3})",
            started.elapsed().as_secs_f64(),
            m.composite_score_m * 1e3,
            m.mean_deviation_m * 1e3,
            m.hausdorff_m * 1e3,
            m.curvature_error
        );
    }
    if let Some(reason) = &trainer.init().reason {
        eprintln!("ropetrick: init: {reason}");
    }
    if let Some(share) = trainer.init().base_lag_turn {
        if share < 1.0 {
            eprintln!(
                "ropetrick: base: {:.0} % of the lag turned with the target, the rest following it ahead",
                share * 100.0
            );
        } else {
            eprintln!("ropetrick: base: follow-tangent (the whole lag turned with the target)");
        }
    }

    let bar = progress_bar("step", total_steps, trainer.steps_done());
    let checkpoint_every = Duration::from_secs(args.checkpoint_every_s);
    let mut last_checkpoint = Instant::now();
    while !trainer.is_done() {
        let report = trainer
            .run_episode()
            .with_context(|| format!("training step {}", trainer.steps_done() + 1))?;
        bar.set_position(trainer.steps_done() as u64);
        bar.set_message(match report.best_composite_score_m {
            Some(best) => format!("{} best composite {:.3} mm", report.phase, best * 1e3),
            None => format!("{} return {:.3e}", report.phase, report.episode_return),
        });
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

    eprintln!(
        "ropetrick: {} steps in {:.0} s",
        outcome.reward_curve.len(),
        started.elapsed().as_secs_f64(),
    );
    for rollout in outcome.rollouts() {
        let m = &rollout.metrics;
        eprintln!(
            "ropetrick: {:>14}: composite {:.3} mm (mean deviation {:.3} mm, Hausdorff {:.3} mm, curvature error {:.3})",
            rollout.name,
            m.composite_score_m * 1e3,
            m.mean_deviation_m * 1e3,
            m.hausdorff_m * 1e3,
            m.curvature_error
        );
    }
    eprintln!(
        "ropetrick: delivered {} (path.gcode); every controller's G-code is in gcode/",
        outcome.delivered.controller
    );
    eprintln!("ropetrick: artifacts in {}", args.out.display());
    Ok(())
}
