//! `ropetrick pretrain --out DIR [--budget-s S]`: train the target-conditioned generalist
//! (`trainer::generalist`) on the seeded curve distribution at a default job's fluid and nozzle,
//! with a progress bar, checkpoints (`DIR/checkpoint/`, `--resume` continues one) and, at the
//! end, the pretrained weights: `DIR/manifest.json`, `DIR/weights.json` and `DIR/LICENSE`, the
//! layout of the shipped `models/generalist/`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use clap::Args;
use jobs::JobSpec;
use trainer::generalist::{PretrainConfig, Pretrainer};
use trainer::pretrained::{FORMAT, FORMAT_VERSION, Manifest, Pretrained, TrainingRecord};

/// Arguments of `ropetrick pretrain`.
#[derive(Debug, Args)]
pub struct PretrainArgs {
    /// Output directory: the weights, their manifest and licence, and `checkpoint/`.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Stop after this much wall time (s), before `--episodes` if it comes first; the manifest
    /// records the episodes actually run, and `--episodes` with that count reproduces them.
    #[arg(long, value_name = "S")]
    budget_s: Option<f64>,
    /// V-RACER episodes (two-second windows and whole prints over the training curves).
    #[arg(long, default_value_t = 5000)]
    episodes: usize,
    /// Seed of the training curves (the validation curves use seed + 1) and of the learner.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Heights to train at, cm, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "2,3.5,5,6.5,8,10")]
    heights_cm: Vec<f64>,
    /// Training curves at each height.
    #[arg(long, default_value_t = 12)]
    curves_per_height: usize,
    /// Validation curves at each height (they choose the kept policy).
    #[arg(long, default_value_t = 6)]
    validation_per_height: usize,
    /// Curve families to draw, cycled in this order (smooth, arc, corners, spiral, word, line).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "smooth,arc,corners,spiral,word,line"
    )]
    families: Vec<trainer::curves::CurveFamily>,
    /// Weight of the training reward's curvature term (laid against target curvature).
    #[arg(long, default_value_t = 1.0)]
    curvature_weight: f64,
    /// Hindsight regression before V-RACER: noisy prints of each training task per round, each
    /// relabelled as its own target (0: none, the shipped weights' setting).
    #[arg(long, default_value_t = 0)]
    hindsight_prints: usize,
    /// Hindsight rounds (the first round prints with the base, later ones with the regressed
    /// policy).
    #[arg(long, default_value_t = 1)]
    hindsight_rounds: usize,
    /// Passes over the relabelled pairs per round.
    #[arg(long, default_value_t = 40)]
    hindsight_epochs: usize,
    /// Dead band the residual acts through while training (a fraction of each action's
    /// bound; see `--deadbands` for the one the writer keeps).
    #[arg(long, default_value_t = 0.0)]
    deadband: f64,
    /// Share of the lag the base turns with the target's tangent, in [0, 1]: 1 is
    /// follow-tangent (the shipped writer's base), smaller shares the lag blends a job may
    /// choose as its own base (above 5 cm they print far better than follow-tangent).
    #[arg(long, default_value_t = 1.0)]
    lag_turn: f64,
    /// Length of a training window, s (the residual task's `window_s`).
    #[arg(long, default_value_t = 2.0)]
    window_s: f64,
    /// Dead bands (fractions of each residual action's bound) tried on the kept policy after
    /// training, on the validation curves; the best is written into the manifest as the
    /// writer's own (jobs try it beside 0, 0.05, 0.15 and 0.3 on each target). Default: none tried,
    /// the writer's own is `--deadband`.
    #[arg(long, value_delimiter = ',')]
    deadbands: Vec<f64>,
    /// Validate every this many episodes.
    #[arg(long, default_value_t = 50)]
    eval_every: usize,
    /// The learner's Adam learning rate (default: a job's).
    #[arg(long, value_name = "RATE")]
    learning_rate: Option<f64>,
    /// libtorch intra-op threads (default: libtorch's, one per core).
    #[arg(long, env = "ROPETRICK_TORCH_THREADS")]
    torch_threads: Option<usize>,
    /// Save a checkpoint at least this often (seconds of wall time).
    #[arg(long, default_value_t = 300)]
    checkpoint_every_s: u64,
    /// Continue from DIR/checkpoint if it exists.
    #[arg(long)]
    resume: bool,
    /// Start from the writer in this directory (its `manifest.json` and `weights.json`, e.g.
    /// `models/generalist`) instead of an untrained network: it is validated first and kept
    /// unless a later policy validates better. Not with `--hindsight-prints`. A resumed run
    /// takes its policy from the checkpoint.
    #[arg(long, value_name = "DIR")]
    init: Option<PathBuf>,
}

/// The environment a default job builds (fluid, nozzle, speed bound, control period): the
/// weights fit exactly the jobs that keep those defaults.
fn default_job_config(seed: u64) -> Result<PretrainConfig> {
    let spec = JobSpec::from_json(r#"{"target": {"preset": "line"}}"#)
        .and_then(JobSpec::normalised)
        .map_err(|e| anyhow!("the default job spec: field `{}`: {}", e.field, e.reason))?;
    let job = worker::convert(&spec).context("converting the default job spec")?;
    Ok(PretrainConfig::defaults(job.env, seed))
}

fn command_line(args: &PretrainArgs, episodes: usize, init_source: Option<&str>) -> String {
    format!(
        "ropetrick pretrain --out DIR --seed {} --episodes {episodes} --heights-cm {} --curves-per-height {} --validation-per-height {} --families {} --curvature-weight {} --hindsight-prints {} --hindsight-rounds {} --hindsight-epochs {} --deadband {}{} --eval-every {}",
        args.seed,
        args.heights_cm
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join(","),
        args.curves_per_height,
        args.validation_per_height,
        args.families
            .iter()
            .map(|f| f.name())
            .collect::<Vec<_>>()
            .join(","),
        args.curvature_weight,
        args.hindsight_prints,
        args.hindsight_rounds,
        args.hindsight_epochs,
        args.deadband,
        if args.deadbands.is_empty() {
            String::new()
        } else {
            format!(
                " --deadbands {}",
                args.deadbands
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            )
        },
        args.eval_every
    ) + &if args.lag_turn != 1.0 {
        format!(" --lag-turn {}", args.lag_turn)
    } else {
        String::new()
    } + &if args.window_s != 2.0 {
        format!(" --window-s {}", args.window_s)
    } else {
        String::new()
    } + &init_source
        .map(|dir| format!(" --init {dir}"))
        .unwrap_or_default()
        + &args
            .learning_rate
            .map(|rate| format!(" --learning-rate {rate}"))
            .unwrap_or_default()
}

fn output_of(program: &str, args: &[&str]) -> Option<String> {
    let out = std::process::Command::new(program)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Runs `ropetrick pretrain`.
pub fn run(args: PretrainArgs) -> Result<()> {
    if let Some(b) = args.budget_s
        && !(b.is_finite() && b > 0.0)
    {
        return Err(anyhow!(
            "--budget-s must be a positive number of seconds, got {b}"
        ));
    }
    if let Some(n) = args.torch_threads {
        tch::set_num_threads(n as i32);
    }
    let mut config = default_job_config(args.seed)?;
    config.heights_m = args.heights_cm.iter().map(|h| h / 100.0).collect();
    config.curves_per_height = args.curves_per_height;
    config.validation_per_height = args.validation_per_height;
    config.episodes = args.episodes;
    config.eval_every = args.eval_every;
    config.residual.curvature_weight = args.curvature_weight;
    config.families = args.families.clone();
    config.hindsight.prints_per_task = args.hindsight_prints;
    config.hindsight.rounds = args.hindsight_rounds;
    config.hindsight.epochs = args.hindsight_epochs;
    config.deadbands = args.deadbands.clone();
    config.residual.deadband = args.deadband;
    config.residual.lag_turn = args.lag_turn;
    config.residual.window_s = args.window_s;
    // what the validation ratios are relative to
    let base = if args.lag_turn == 1.0 {
        "follow-tangent".to_string()
    } else {
        format!("the base turning {} of the lag", args.lag_turn)
    };
    if let Some(rate) = args.learning_rate {
        config.learner.learning_rate = rate;
    }
    let checkpoint_dir = args.out.join("checkpoint");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let started = Instant::now();
    eprintln!(
        "ropetrick: stabilising {} heights and recording the base on {} curves...",
        config.heights_m.len(),
        config.heights_m.len() * (config.curves_per_height + config.validation_per_height)
    );
    let mut run = if args.resume && checkpoint_dir.is_dir() {
        let run = Pretrainer::load_checkpoint(config, &checkpoint_dir)
            .with_context(|| format!("resuming from {}", checkpoint_dir.display()))?;
        eprintln!("ropetrick: resumed at episode {}", run.episodes_done());
        run
    } else {
        Pretrainer::new(config).context("setting up the pretraining")?
    };
    // a resumed run's checkpoint already holds the policy it started from
    let init = match &args.init {
        Some(dir) => Some(
            Pretrained::load_dir(dir)
                .with_context(|| format!("loading the --init weights in {}", dir.display()))?,
        ),
        None => None,
    };
    let fresh_run = run.episodes_done() == 0 && run.reports().is_empty();
    if !fresh_run {
        // The checkpoint holds the policy; --init may only name the writer it started from.
        match (run.started_from(), &init) {
            (Some(start), Some(weights))
                if start.weights_sha256 != weights.manifest().weights_sha256 =>
            {
                return Err(anyhow!(
                    "--init: the checkpoint's run started from {} (sha256 {}), not {} (sha256 {}); resume without --init or with that writer",
                    start.source,
                    start.weights_sha256,
                    weights.source(),
                    weights.manifest().weights_sha256
                ));
            }
            (None, Some(weights)) => {
                return Err(anyhow!(
                    "--init: the checkpoint records no starting writer (its run started from an untrained network, or was saved before checkpoints recorded one), so it cannot start from {} now; resume without --init",
                    weights.source()
                ));
            }
            _ => {}
        }
    }
    if let Some(weights) = &init
        && fresh_run
    {
        let r = run
            .start_from(weights)
            .with_context(|| format!("starting from {}", weights.source()))?;
        eprintln!(
            "ropetrick: starting from {} (sha256 {}): validation {:.4} of {base}, best {:.4}",
            weights.source(),
            weights.manifest().weights_sha256,
            r.validation_ratio,
            r.best_ratio
        );
    }
    eprintln!(
        "ropetrick: {} tasks ready in {:.0} s",
        run.env().tasks().len(),
        started.elapsed().as_secs_f64()
    );
    if run.hindsight_pending() {
        let hs = &run.config().hindsight;
        let prints = hs.rounds
            * run.config().heights_m.len()
            * run.config().curves_per_height
            * hs.prints_per_task;
        let bar = crate::train::progress_bar("hindsight print", prints, 0);
        let reports = run
            .run_hindsight(&mut |done, _| bar.set_position(done as u64))
            .context("the hindsight regression")?;
        bar.finish_and_clear();
        for r in reports {
            eprintln!(
                "ropetrick: hindsight round {}: {} demonstrations, regression loss {:.4}, gain {}, validation {:.4} of {base}, best {:.4} ({:.0} s)",
                r.hindsight_round.unwrap_or(0) + 1,
                r.demonstrations,
                r.regression_loss.unwrap_or(f64::NAN),
                r.gain.unwrap_or(f64::NAN),
                r.validation_ratio,
                r.best_ratio,
                r.wall_time_s
            );
        }
        run.save_checkpoint(&checkpoint_dir)?;
    }
    let bar = crate::train::progress_bar("episode", run.config().episodes, run.episodes_done());
    let checkpoint_every = Duration::from_secs(args.checkpoint_every_s);
    let mut last_checkpoint = Instant::now();
    let budget = args.budget_s.map(Duration::from_secs_f64);
    while !run.is_done() && budget.is_none_or(|b| started.elapsed() < b) {
        let report = run
            .run_episode()
            .with_context(|| format!("episode {}", run.episodes_done() + 1))?;
        bar.set_position(run.episodes_done() as u64);
        if let Some(r) = report {
            bar.set_message(format!(
                "validation {:.3} of the base (best {:.3})",
                r.validation_ratio, r.best_ratio
            ));
            let line = format!(
                "episode {:>6}: validation {:.4} of {base}, best {:.4} ({:.0} s)",
                r.episode, r.validation_ratio, r.best_ratio, r.wall_time_s
            );
            if bar.is_hidden() {
                eprintln!("ropetrick: {line}");
            } else {
                bar.println(line);
            }
        }
        if last_checkpoint.elapsed() >= checkpoint_every {
            run.save_checkpoint(&checkpoint_dir)?;
            last_checkpoint = Instant::now();
        }
    }
    bar.finish_and_clear();
    // A run stopped by its budget between validations validates once more, so the kept policy
    // has seen every episode.
    if run
        .reports()
        .last()
        .is_none_or(|r| r.episode != run.episodes_done())
    {
        run.validate_and_keep()?;
    }
    run.save_checkpoint(&checkpoint_dir)?;
    for r in run.choose_deadband().context("trying the dead bands")? {
        eprintln!(
            "ropetrick: dead band {}: validation {:.4} of {base}, best {:.4} ({:.0} s)",
            r.deadband.unwrap_or(0.0),
            r.validation_ratio,
            r.best_ratio,
            r.wall_time_s
        );
    }

    let cfg = run.config();
    let started_from = run.started_from();
    // A writer kept unchanged was validated here only on average over these heights: it keeps
    // the range its own manifest claims.
    let height_range_m = match started_from {
        Some(start) if run.keeps_starting_writer() => {
            eprintln!(
                "ropetrick: no policy validated better than the starting writer: it is written back unchanged, with its own height range [{}, {}] m",
                start.height_range_m[0], start.height_range_m[1]
            );
            start.height_range_m
        }
        _ => [
            cfg.heights_m.iter().copied().fold(f64::INFINITY, f64::min),
            cfg.heights_m
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max),
        ],
    };
    let (named, normaliser) = run.best();
    let network = run.learner().net().shape().clone();
    let manifest = Manifest {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        observation_layout: trainer::residual::CONTACT_OBSERVATION_LAYOUT,
        dof: cfg.env.dof.clone(),
        network,
        base: trainer::BaseKind::FollowTangent,
        residual: trainer::residual::ResidualConfig {
            deadband: run.deadband(),
            ..cfg.residual.clone()
        },
        sim: cfg.env.sim,
        max_speed_m_s: cfg.env.max_speed_m_s,
        control_period_s: cfg.env.control_period_s,
        height_range_m,
        weights_sha256: String::new(),
        training: TrainingRecord {
            command: command_line(
                &args,
                run.episodes_done(),
                started_from.map(|s| s.source.as_str()),
            ),
            seed: cfg.seed,
            episodes: run.episodes_done(),
            best_episode: run.best_episode(),
            validation_ratio: run.best_ratio(),
            heights_m: cfg.heights_m.clone(),
            curves_per_height: cfg.curves_per_height,
            validation_per_height: cfg.validation_per_height,
            families: cfg.families.clone(),
            wall_s: started.elapsed().as_secs_f64(),
            machine: format!(
                "{} cores, {}",
                std::thread::available_parallelism().map_or(0, |n| n.get()),
                std::env::consts::OS
            ),
            commit: output_of("git", &["describe", "--always", "--dirty"])
                .unwrap_or_else(|| "unknown".into()),
            date: output_of("date", &["-u", "+%Y-%m-%dT%H:%M:%SZ"])
                .unwrap_or_else(|| "unknown".into()),
            init_weights_sha256: started_from.map(|s| s.weights_sha256.clone()),
        },
        license: "MIT OR Apache-2.0".into(),
        // the default fine-tune: a shipped manifest sets its recipe from the held-out bench
        fine_tune: Default::default(),
    };
    let written = Pretrained::write_dir(&args.out, manifest, &named, normaliser)
        .with_context(|| format!("writing the weights into {}", args.out.display()))?;
    std::fs::write(
        args.out.join("LICENSE"),
        "These weights were trained by `ropetrick pretrain` on ropetrick's own simulator and\n\
         curve distribution (no outside data). They are licensed like ropetrick itself, under\n\
         either of the MIT licence or the Apache License 2.0, at your option\n\
         (SPDX: MIT OR Apache-2.0).\n",
    )
    .context("writing the weights' licence")?;
    eprintln!(
        "ropetrick: {} episodes in {:.0} s; kept policy at {:.4} of {base} on the validation curves",
        run.episodes_done(),
        started.elapsed().as_secs_f64(),
        run.best_ratio()
    );
    eprintln!(
        "ropetrick: weights {} (sha256 {}) in {}",
        trainer::pretrained::WEIGHTS_FILE,
        written.manifest().weights_sha256,
        args.out.display()
    );
    Ok(())
}
