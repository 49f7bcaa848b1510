//! Pretrained weights: they round-trip through their files; loading refuses a damaged weights
//! file, another observation layout, another manifest version and tensors that do not match
//! the manifest's network, each with a message that says so; `fits` names why a job cannot use
//! them; a job started from them rolls out their zero-shot path first and, on follow-tangent,
//! starts its policy from them, through their dead band; the shipped weights pass every check;
//! at 2 cm the zero-shot line is printed on the steady lag and beats follow-lagged; a fine-tune
//! holds the writer still through its critic's burn-in where the writer's manifest or the job
//! asks.

use trainer::generalist::max_steps_for;
use trainer::pretrained::{
    FORMAT, FORMAT_VERSION, FineTuneRecipe, MANIFEST_FILE, Manifest, Pretrained, TrainingRecord,
    WEIGHTS_FILE, Writers,
};
use trainer::{
    BaseKind, Dof, EnvConfig, InitKind, TrainConfig, TrainError, Trainer, Vracer,
    ZERO_SHOT_DEADBANDS, ZERO_SHOT_SMOOTHINGS,
};

fn job(height_m: f64) -> TrainConfig {
    let mut env = EnvConfig::straight_line(0.03, 0.05).unwrap();
    env.height_m = height_m;
    env.min_height_m = 0.01;
    env.max_height_m = 0.125;
    env.max_steps = max_steps_for(0.03, env.control_period_s);
    let mut cfg = TrainConfig::job_default(env, 3);
    cfg.base = BaseKind::FollowTangent;
    cfg.episodes = 0;
    cfg
}

/// Weights for `cfg`'s network, from a fresh learner whose mean head is nudged off zero (so a
/// policy started from them differs from the base).
fn write_weights(dir: &std::path::Path, cfg: &TrainConfig) -> Pretrained {
    write_weights_with_std(dir, cfg, None)
}

/// [`write_weights`], with every action's σ set to `std` where given (a trained writer's σ has
/// shrunk).
fn write_weights_with_std(
    dir: &std::path::Path,
    cfg: &TrainConfig,
    std: Option<f64>,
) -> Pretrained {
    let obs_dim = 2 * cfg.residual.lookahead_points + 2 + 2 + 2 + 3 + 2 + 1;
    let bounds = [(-1.0, 1.0), (-1.0, 1.0)];
    let learner = Vracer::new(cfg.learner.clone(), cfg.network, obs_dim, &bounds, 9).unwrap();
    let mut named: Vec<(String, tch::Tensor)> = learner
        .net()
        .names()
        .iter()
        .cloned()
        .zip(learner.net().snapshot())
        .collect();
    for (name, t) in &mut named {
        if let (Some(std), "sigma_param") = (std, name.as_str()) {
            let _ = t.fill_(trainer::policy::param_from_std(std));
        }
        if name == "head.bias" {
            // mean rows 1.. : a constant normal-offset rate of tanh(0.45) = 0.42 of its
            // bound, outside every zero-shot dead band (0.3 at most), so each lets it through
            let _ = t.narrow(0, 1, 1).fill_(0.45);
        }
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        observation_layout: trainer::residual::CONTACT_OBSERVATION_LAYOUT,
        dof: cfg.env.dof.clone(),
        network: learner.net().shape().clone(),
        base: BaseKind::FollowTangent,
        residual: cfg.residual.clone(),
        sim: cfg.env.sim,
        max_speed_m_s: cfg.env.max_speed_m_s,
        control_period_s: cfg.env.control_period_s,
        height_range_m: [0.02, 0.10],
        weights_sha256: String::new(),
        training: TrainingRecord {
            command: "test".into(),
            seed: 9,
            episodes: 0,
            best_episode: None,
            validation_ratio: 1.0,
            heights_m: vec![0.02, 0.10],
            curves_per_height: 1,
            validation_per_height: 1,
            families: Vec::new(),
            wall_s: 0.0,
            machine: "test".into(),
            commit: "unknown".into(),
            date: "unknown".into(),
            init_weights_sha256: None,
        },
        license: "MIT OR Apache-2.0".into(),
        fine_tune: Default::default(),
    };
    Pretrained::write_dir(dir, manifest, &named, learner.normaliser()).unwrap()
}

fn refusal(dir: &std::path::Path) -> String {
    match Pretrained::load_dir(dir) {
        Err(e @ TrainError::Pretrained { .. }) => e.to_string(),
        Err(other) => panic!("not a pretrained-weights refusal: {other}"),
        Ok(_) => panic!("loaded"),
    }
}

fn edit_manifest(dir: &std::path::Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(MANIFEST_FILE);
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut value);
    std::fs::write(&path, serde_json::to_vec(&value).unwrap()).unwrap();
}

#[test]
fn weights_round_trip_through_their_files() {
    let dir = tempfile::tempdir().unwrap();
    let written = write_weights(dir.path(), &job(0.05));
    let loaded = Pretrained::load_dir(dir.path()).unwrap();
    assert_eq!(written, loaded);
    assert_eq!(loaded.manifest().weights_sha256.len(), 64);
}

#[test]
fn a_damaged_weights_file_is_refused_by_its_checksum() {
    let dir = tempfile::tempdir().unwrap();
    write_weights(dir.path(), &job(0.05));
    let path = dir.path().join(WEIGHTS_FILE);
    let mut bytes = std::fs::read(&path).unwrap();
    // one digit of one value changed: still valid JSON, another network
    let at = bytes
        .windows(2)
        .position(|w| w[0] == b'.' && w[1].is_ascii_digit())
        .unwrap()
        + 1;
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(&path, &bytes).unwrap();
    let message = refusal(dir.path());
    assert!(message.contains("checksum mismatch"), "{message}");
    assert!(message.contains("ropetrick pretrain"), "{message}");
}

#[test]
fn another_observation_layout_or_manifest_version_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    write_weights(dir.path(), &job(0.05));
    edit_manifest(dir.path(), |m| m["observation_layout"] = 1.into());
    let message = refusal(dir.path());
    assert!(
        message.contains("observation layout 1") && message.contains("retrain"),
        "{message}"
    );

    write_weights(dir.path(), &job(0.05));
    edit_manifest(dir.path(), |m| m["format_version"] = 99.into());
    let message = refusal(dir.path());
    assert!(message.contains("format version 99"), "{message}");

    write_weights(dir.path(), &job(0.05));
    edit_manifest(dir.path(), |m| m["format"] = "something-else".into());
    let message = refusal(dir.path());
    assert!(
        message.contains("not a ropetrick pretrained-policy manifest"),
        "{message}"
    );
}

#[test]
fn a_manifest_whose_dead_band_is_out_of_range_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    write_weights(dir.path(), &job(0.05));
    edit_manifest(dir.path(), |m| {
        m["residual"]["deadband"] = serde_json::json!(1.5)
    });
    let message = refusal(dir.path());
    assert!(message.contains("residual.deadband"), "{message}");
}

#[test]
fn a_manifest_whose_smoothing_is_out_of_range_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    write_weights(dir.path(), &job(0.05));
    edit_manifest(dir.path(), |m| {
        m["residual"]["smoothing"] = serde_json::json!(1.0)
    });
    let message = refusal(dir.path());
    assert!(message.contains("residual.smoothing"), "{message}");
}

#[test]
fn tensors_that_do_not_match_the_manifests_network_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_weights(dir.path(), &job(0.05));
    // the manifest claims a narrower network than the (intact, checksummed) weights hold
    edit_manifest(dir.path(), |m| {
        m["network"]["hidden_sizes"] = serde_json::json!([64, 128]);
    });
    let message = refusal(dir.path());
    assert!(
        message.contains("does not match the manifest's network"),
        "{message}"
    );
}

#[test]
fn fits_names_why_a_job_cannot_start_from_the_weights() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    assert_eq!(weights.fits(&job(0.05)), Ok(()));
    let high = weights.fits(&job(0.12)).unwrap_err();
    assert!(
        high.contains("heights 2.0–10.0 cm") && high.contains("12.0 cm"),
        "{high}"
    );
    let mut vz = job(0.05);
    vz.env.dof = vec![Dof::Vx, Dof::Vy, Dof::Vz];
    assert!(
        weights
            .fits(&vz)
            .unwrap_err()
            .contains("degrees of freedom")
    );
    let mut fluid = job(0.05);
    fluid.env.sim.fluid.viscosity_pa_s *= 2.0;
    assert!(weights.fits(&fluid).unwrap_err().contains("fluid"));
    let mut wide = job(0.05);
    wide.learner.hidden_sizes = vec![64, 64];
    assert!(weights.fits(&wide).unwrap_err().contains("network"));
}

/// With zero episodes the kept policy is the writer through the best-composite pair
/// (`fine_tune_deadband`, `fine_tune_smoothing`, on the base of `fine_tune_lag_turn`). The
/// zero-shot print is that same print, unless its own pair was chosen for beating
/// follow-lagged on all three measures, or it was mirror-averaged: then it beats
/// follow-lagged on all three or has a composite below the kept policy's, and it is no worse
/// than follow-tangent's.
fn assert_kept_writer_and_zero_shot_agree(
    init: &trainer::InitReport,
    outcome: &trainer::TrainOutcome,
    zero_shot: &trainer::Rollout,
) {
    let baseline = |name: &str| {
        outcome
            .baselines
            .iter()
            .find(|r| r.name == name)
            .unwrap()
            .metrics
            .clone()
    };
    let same_pair = (init.deadband, init.smoothing, init.lag_turn)
        == (
            init.fine_tune_deadband,
            init.fine_tune_smoothing,
            init.fine_tune_lag_turn,
        )
        && init.mirror_averaged == Some(false);
    if same_pair {
        assert_eq!(outcome.policy.deposited, zero_shot.deposited);
        return;
    }
    let composite = zero_shot.metrics.composite_score_m;
    let kept = outcome.policy.metrics.composite_score_m;
    if trainer::beats_on_all_three(&zero_shot.metrics, &baseline("follow-lagged")) {
        assert!(composite <= baseline("follow-tangent").composite_score_m);
        if init.mirror_averaged == Some(false) {
            assert!(kept <= composite);
        }
    } else {
        // no print beat follow-lagged: the zero-shot print is the best composite of all, the
        // mirror-averaged writer's, below the writer's own best
        assert_eq!(init.mirror_averaged, Some(true));
        assert!(composite <= kept);
    }
}

#[test]
fn a_pretrained_job_rolls_out_its_zero_shot_path_and_starts_its_policy_there() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let mut trainer = Trainer::with_pretrained(job(0.05), Some(&weights)).unwrap();
    let init = trainer.init().clone();
    assert_eq!(init.policy_init, InitKind::Pretrained);
    assert!(init.zero_shot && init.reason.is_none());
    let zero_shot = trainer.zero_shot().unwrap().clone();
    let outcome = trainer.finish().unwrap();
    // zero episodes: the kept policy is the writer itself, through the best-composite pair
    assert_kept_writer_and_zero_shot_agree(&init, &outcome, &zero_shot);
    let tangent = outcome
        .baselines
        .iter()
        .find(|r| r.name == "follow-tangent")
        .unwrap();
    assert_ne!(
        zero_shot.deposited, tangent.deposited,
        "the nudged writer is not its base"
    );
    assert!(outcome.baselines.iter().any(|r| r.name == "pretrained"));

    // On the refine plan the writer still gives the zero-shot path; the policy starts fresh.
    let mut refine = job(0.05);
    refine.base = BaseKind::Refine;
    refine.refine.ilc_iterations = 1;
    refine.refine.cma_generations = 0;
    let trainer = Trainer::with_pretrained(refine, Some(&weights)).unwrap();
    assert_eq!(trainer.init().policy_init, InitKind::Scratch);
    assert!(
        trainer
            .init()
            .reason
            .as_deref()
            .unwrap()
            .contains("refine plan")
    );
    assert_eq!(trainer.zero_shot().unwrap().deposited, zero_shot.deposited);

    // Scratch asked for: no zero-shot path at all.
    let mut scratch = job(0.05);
    scratch.init = InitKind::Scratch;
    let trainer = Trainer::with_pretrained(scratch, Some(&weights)).unwrap();
    assert!(trainer.zero_shot().is_none());
    assert_eq!(trainer.init().policy_init, InitKind::Scratch);
}

/// The baseline prints made for the zero-shot choice are the ones the result reports, not
/// printed again at the end: after training episodes on the same task, a fresh print of each
/// baseline from the task's snapshot is the same print, point for point.
#[test]
fn the_results_baselines_are_the_prints_made_for_the_zero_shot_choice() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let mut cfg = job(0.05);
    cfg.episodes = 2;
    let mut trainer = Trainer::with_pretrained(cfg, Some(&weights)).unwrap();
    while !trainer.is_done() {
        trainer.run_episode().unwrap();
    }
    let outcome = trainer.finish().unwrap();
    for baseline in trainer::baselines::Baseline::ALL {
        let mut env = trainer.env().clone();
        trainer::baselines::run(&mut env, baseline, trainer.config().follow_speed_m_s);
        let reported = outcome
            .baselines
            .iter()
            .find(|r| r.name == baseline.name())
            .unwrap();
        assert_eq!(
            reported.deposited,
            env.deposited_since_snapshot(),
            "{}",
            baseline.name()
        );
        assert_eq!(
            reported.metrics.composite_score_m,
            env.scored().1,
            "{}",
            baseline.name()
        );
    }
}

/// The zero-shot print tries the writer's own dead band and each of `ZERO_SHOT_DEADBANDS`, each
/// with every one of `ZERO_SHOT_SMOOTHINGS`; the policy started from the writer then acts
/// through the pair of the best composite, and the zero-shot print is that one or one that
/// beats follow-lagged on all three. Here the writer's band is 0.5: the nudged mean (0.42 of a
/// bound) lies inside it, so that candidate prints follow-tangent exactly, while the smaller
/// bands let the nudge through. A job trained from scratch keeps no band.
#[test]
fn the_zero_shot_print_keeps_the_best_dead_band_and_smoothing_and_the_policy_acts_through_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut banded = job(0.05);
    banded.residual.deadband = 0.5;
    let weights = write_weights(dir.path(), &banded);
    assert_eq!(weights.fits(&job(0.05)), Ok(()));
    let mut trainer = Trainer::with_pretrained(job(0.05), Some(&weights)).unwrap();
    let init = trainer.init().clone();
    assert_eq!(init.policy_init, InitKind::Pretrained);
    let in_lists = |band: f64, smoothing: f64| {
        (band == 0.5 || ZERO_SHOT_DEADBANDS.contains(&band))
            && ZERO_SHOT_SMOOTHINGS.contains(&smoothing)
    };
    let (band, smoothing) = (
        init.fine_tune_deadband.expect("a fine-tune band"),
        init.fine_tune_smoothing.expect("a fine-tune smoothing"),
    );
    assert!(in_lists(band, smoothing), "{band}, {smoothing}");
    assert_eq!(trainer.config().residual.deadband, band);
    assert_eq!(trainer.config().residual.smoothing, smoothing);
    // the base the fine-tune acts on: follow-tangent or one of the blends tried
    let lag_turn = init
        .fine_tune_lag_turn
        .expect("a fine-tune share of the lag");
    assert!(
        lag_turn == 1.0 || trainer::ZERO_SHOT_LAG_TURNS.contains(&lag_turn),
        "{lag_turn}"
    );
    assert_eq!(trainer.config().residual.lag_turn, lag_turn);
    let print_pair = (
        init.deadband.expect("a zero-shot band"),
        init.smoothing.expect("a zero-shot smoothing"),
    );
    assert!(in_lists(print_pair.0, print_pair.1), "{print_pair:?}");
    let zero_shot = trainer.zero_shot().unwrap().clone();
    let outcome = trainer.finish().unwrap();
    assert_kept_writer_and_zero_shot_agree(&init, &outcome, &zero_shot);
    let tangent = outcome
        .baselines
        .iter()
        .find(|r| r.name == "follow-tangent")
        .unwrap();
    // follow-tangent is among the candidates (the 0.5 band), so the kept one is no worse
    assert!(
        outcome.policy.metrics.composite_score_m <= tangent.metrics.composite_score_m,
        "kept writer {} mm, follow-tangent {} mm",
        outcome.policy.metrics.composite_score_m * 1e3,
        tangent.metrics.composite_score_m * 1e3
    );
    let mut scratch = job(0.05);
    scratch.init = InitKind::Scratch;
    let trainer = Trainer::with_pretrained(scratch, Some(&weights)).unwrap();
    assert_eq!(trainer.config().residual.deadband, 0.0);
    assert_eq!(trainer.init().deadband, None);
    assert_eq!(trainer.config().residual.smoothing, 0.0);
    assert_eq!(trainer.init().smoothing, None);
    assert_eq!(trainer.init().fine_tune_deadband, None);
    assert_eq!(trainer.config().residual.lag_turn, 1.0);
    assert_eq!(trainer.init().lag_turn, None);

    // A fine-tune checkpointed and resumed goes on through the same band.
    let mut fine = job(0.05);
    fine.episodes = 2;
    let mut first = Trainer::with_pretrained(fine.clone(), Some(&weights)).unwrap();
    first.run_episode().unwrap();
    let dir = tempfile::tempdir().unwrap();
    first.save_checkpoint(dir.path()).unwrap();
    let resumed =
        Trainer::load_checkpoint_with_pretrained(fine, dir.path(), Some(&weights)).unwrap();
    assert_eq!(resumed.config().residual.deadband, band);
    assert_eq!(resumed.init().fine_tune_deadband, Some(band));
    assert_eq!(resumed.config().residual.smoothing, smoothing);
    assert_eq!(resumed.init().fine_tune_smoothing, Some(smoothing));
    assert_eq!(resumed.config().residual.lag_turn, lag_turn);
    assert_eq!(resumed.init().fine_tune_lag_turn, Some(lag_turn));
    assert_eq!(
        (
            resumed.init().deadband.unwrap(),
            resumed.init().smoothing.unwrap()
        ),
        print_pair
    );
    assert_eq!(resumed.episodes_done(), 1);
}

/// A checkpoint records where its policy started: resumed beside another writer (the shipped
/// ones changed under a running job, or `--pretrained` did), the policy goes on as it was and
/// the result does not claim it fine-tunes the new writer; beside its own writer it does.
#[test]
fn a_resumed_policy_keeps_the_writer_it_started_from() {
    let dir = tempfile::tempdir().unwrap();
    let first_writer = write_weights(&dir.path().join("first"), &job(0.05));
    let other_writer = write_weights_with_std(&dir.path().join("other"), &job(0.05), Some(0.1));
    let first_sha = first_writer.manifest().weights_sha256.clone();
    let other_sha = other_writer.manifest().weights_sha256.clone();
    assert_ne!(first_sha, other_sha);
    let mut fine = job(0.05);
    fine.episodes = 2;
    let mut run = Trainer::with_pretrained(fine.clone(), Some(&first_writer)).unwrap();
    assert_eq!(run.init().policy_init, InitKind::Pretrained);
    run.run_episode().unwrap();
    let checkpoint = dir.path().join("checkpoint");
    run.save_checkpoint(&checkpoint).unwrap();

    let same =
        Trainer::load_checkpoint_with_pretrained(fine.clone(), &checkpoint, Some(&first_writer))
            .unwrap();
    assert_eq!(same.init().policy_init, InitKind::Pretrained);
    assert_eq!(same.init().reason, None);
    assert!(same.init().fine_tune_deadband.is_some());

    let moved =
        Trainer::load_checkpoint_with_pretrained(fine, &checkpoint, Some(&other_writer)).unwrap();
    let init = moved.init();
    assert_eq!(init.policy_init, InitKind::Scratch, "{init:?}");
    let reason = init.reason.as_deref().unwrap();
    assert!(
        reason.contains("another writer") && reason.contains(&first_sha),
        "{reason}"
    );
    assert_eq!(init.fine_tune_deadband, None);
    assert_eq!(init.fine_tune_lag_turn, None);
    // the zero-shot print is the writer's it resumed beside, and says so
    assert!(init.zero_shot && moved.zero_shot().is_some());
    assert_eq!(init.weights_sha256.as_deref(), Some(other_sha.as_str()));
    assert_eq!(moved.episodes_done(), 1);
    // saved again, it still records the first writer
    let again = dir.path().join("again");
    moved.save_checkpoint(&again).unwrap();
    let state = std::fs::read_to_string(again.join("trainer_state.json")).unwrap();
    assert!(state.contains(&first_sha), "{state:.300}");
}

#[test]
fn the_shipped_weights_pass_every_check_and_fit_a_default_job() {
    let weights = Pretrained::shipped().expect("the shipped weights load");
    assert_eq!(weights.fits(&job(0.05)), Ok(()));
    assert!(weights.manifest().training.episodes > 0);
}

/// The shipped writers split the heights: 2–5 cm on follow-tangent, 6.5–10 cm on the base
/// turning half the lag. A job gets the writer whose range holds its height, else the nearest
/// (the lower of two as near); `Writers::one` serves every height.
#[test]
fn each_height_gets_the_shipped_writer_made_for_it() {
    let writers = Writers::shipped().expect("both shipped writers load");
    let [low, high] = writers.all() else {
        panic!("two shipped writers, got {}", writers.all().len())
    };
    assert_eq!(low.manifest().height_range_m, [0.02, 0.05]);
    assert_eq!(low.manifest().residual.lag_turn, 1.0);
    assert_eq!(high.manifest().height_range_m, [0.065, 0.1]);
    assert_eq!(high.manifest().residual.lag_turn, 0.5);
    for weights in [low, high] {
        let h = weights.manifest().height_range_m[1];
        assert_eq!(weights.fits(&job(h)), Ok(()), "{}", weights.source());
    }
    let sha = |w: &Pretrained| w.manifest().weights_sha256.clone();
    for (height_m, expected) in [
        (0.015, low),
        (0.02, low),
        (0.05, low),
        (0.055, low),
        (0.0575, low),
        (0.06, high),
        (0.065, high),
        (0.08, high),
        (0.1, high),
        (0.12, high),
    ] {
        assert_eq!(
            sha(writers.for_height(height_m).unwrap()),
            sha(expected),
            "{height_m} m"
        );
    }
    let one = Writers::one(high.clone());
    assert_eq!(sha(one.for_height(0.02).unwrap()), sha(high));
}

/// A job at 8 cm starts its policy from the 6.5–10 cm writer: inside its heights, so it
/// fine-tunes (on the base of the writer's best print) rather than training from scratch.
#[test]
fn a_job_at_8_cm_fine_tunes_the_high_writer() {
    let writers = Writers::shipped().unwrap();
    let weights = writers.for_height(0.08).unwrap();
    let trainer = Trainer::with_pretrained(job(0.08), Some(weights)).unwrap();
    let init = trainer.init();
    assert!(init.zero_shot && trainer.zero_shot().is_some());
    assert_eq!(init.policy_init, InitKind::Pretrained, "{init:?}");
    assert_eq!(init.reason, None);
    assert_eq!(
        init.weights_sha256.as_deref(),
        Some(weights.manifest().weights_sha256.as_str())
    );
    let lag_turn = init.fine_tune_lag_turn.expect("a fine-tune base");
    assert_eq!(trainer.config().residual.lag_turn, lag_turn);
}

/// The nudged writer of [`write_weights`] on [`job`]'s line at 5 cm, with a fresh residual task
/// for each print.
struct NudgedWriter {
    _dir: tempfile::TempDir,
    cfg: TrainConfig,
    policy: Vracer,
}

/// One print of the nudged writer through one pair of dead band and smoothing.
struct PairPrint {
    pair: (f64, f64),
    /// The task's composite score of the print.
    composite_m: f64,
    metrics: pattern::metrics::Metrics,
    printed: Vec<[f64; 2]>,
}

impl NudgedWriter {
    fn new() -> Self {
        use trainer::env::Environment;
        let dir = tempfile::tempdir().unwrap();
        let cfg = job(0.05);
        let weights = write_weights(dir.path(), &cfg);
        let task = Self::task_for(&cfg);
        let policy = weights
            .learner(cfg.learner.clone(), &task.action_bounds(), 0)
            .unwrap();
        NudgedWriter {
            _dir: dir,
            cfg,
            policy,
        }
    }

    fn task_for(cfg: &TrainConfig) -> trainer::residual::ResidualEnv {
        let env = trainer::PrintingEnv::new(cfg.env.clone()).unwrap();
        trainer::residual::ResidualEnv::new(
            env,
            cfg.residual.clone(),
            trainer::reference::Plan::default(),
            0,
        )
        .unwrap()
    }

    fn task(&self) -> trainer::residual::ResidualEnv {
        Self::task_for(&self.cfg)
    }

    /// The writer's print through each pair of a band and a smoothing, each on a fresh task.
    fn print_each(&self, bands: &[f64], smoothings: &[f64]) -> Vec<PairPrint> {
        let mut prints = Vec::new();
        for &band in bands {
            for &smoothing in smoothings {
                let mut probe = self.task();
                probe.set_deadband(band).unwrap();
                probe.set_smoothing(smoothing).unwrap();
                probe.begin_evaluation();
                trainer::env::evaluate_episode(&mut probe, &self.policy).unwrap();
                prints.push(PairPrint {
                    pair: (band, smoothing),
                    composite_m: probe.inner().scored().1,
                    metrics: probe.inner().metrics().unwrap(),
                    printed: probe.inner().printed().to_vec(),
                });
            }
        }
        prints
    }

    /// [`trainer::choose_zero_shot_filter`] on a fresh task: the zero-shot print's pair, the
    /// fine-tune's, and the pair the task is left acting through.
    fn choose(
        &self,
        bands: &[f64],
        smoothings: &[f64],
        rivals: Option<&trainer::ZeroShotRivals>,
    ) -> ((f64, f64), (f64, f64), (f64, f64)) {
        let mut env = self.task();
        let choice = trainer::choose_zero_shot_filter(
            &mut env,
            &self.policy,
            &self.cfg.residual,
            bands,
            smoothings,
            &[false],
            &[false],
            &[],
            rivals,
        )
        .unwrap();
        let pair = |f: trainer::ZeroShotFilter| (f.deadband, f.smoothing);
        (
            pair(choice.print),
            pair(choice.fine_tune),
            (env.config().deadband, env.config().smoothing),
        )
    }
}

/// The filter chosen for the zero-shot print is the pair of dead band and smoothing whose print
/// scores best of all the pairs tried (each printed again here), and the task is left acting
/// through it; the smoothing changes the print (the nudged writer's correction builds up more
/// slowly through it).
#[test]
fn the_zero_shot_filter_is_the_best_scoring_pair_of_band_and_smoothing() {
    let writer = NudgedWriter::new();
    let (bands, smoothings) = ([0.0, 0.5], [0.0, 0.7]);
    let (print, fine_tune, acting) = writer.choose(&bands, &smoothings, None);
    // without rivals the zero-shot print is the best composite too
    assert_eq!(print, fine_tune);
    assert_eq!(acting, fine_tune);
    let each = writer.print_each(&bands, &smoothings);
    let scores: Vec<((f64, f64), f64)> = each.iter().map(|p| (p.pair, p.composite_m)).collect();
    let best = scores.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().1;
    let kept = scores.iter().find(|s| s.0 == fine_tune).unwrap().1;
    assert_eq!(kept, best, "{scores:?}");
    let prints: Vec<&Vec<[f64; 2]>> = each.iter().map(|p| &p.printed).collect();
    // without a band the nudge acts, and the smoothing changes the print
    assert_ne!(prints[0], prints[1]);
    // inside the band it never acts, whatever the smoothing
    assert_eq!(prints[2], prints[3]);
}

/// A first look makes the prints through its pairs first and hands over their best (by the
/// same rule), with the task acting through it, before the other prints; the whole choice is
/// the one made without a first look.
#[test]
fn a_first_look_chooses_among_its_pairs_and_the_whole_choice_is_unchanged() {
    let writer = NudgedWriter::new();
    let (bands, smoothings) = ([0.0, 0.5], [0.0, 0.7]);
    let lists = trainer::ZeroShotLists {
        deadbands: &bands,
        smoothings: &smoothings,
        mirrorings: &[false],
        steady_lags: &[false],
    };
    let first_pairs = [(0.5, 0.0), (0.5, 0.7)];
    let mut looks = Vec::new();
    let mut env = writer.task();
    let mut then = |env: &mut trainer::residual::ResidualEnv,
                    look: &trainer::ZeroShotChoice,
                    prints: usize,
                    of: usize| {
        looks.push((
            look.print,
            (env.config().deadband, env.config().smoothing),
            prints,
            of,
        ));
        Ok(())
    };
    let whole = trainer::choose_zero_shot_filter_after_a_first_look(
        &mut env,
        &writer.policy,
        &writer.cfg.residual,
        &lists,
        &[],
        None,
        Some(trainer::FirstLook {
            pairs: &first_pairs,
            then: &mut then,
        }),
    )
    .unwrap();
    assert_eq!(looks.len(), 1);
    let (look, acting, prints, of) = looks[0];
    assert!(
        first_pairs.contains(&(look.deadband, look.smoothing)),
        "{look:?}"
    );
    assert_eq!(acting, (look.deadband, look.smoothing));
    assert_eq!((prints, of), (2, 4));
    // inside the band the nudged writer never acts: both first prints are its base, and the
    // tie keeps the first
    assert_eq!((look.deadband, look.smoothing), (0.5, 0.0));
    let (print, fine_tune, _) = writer.choose(&bands, &smoothings, None);
    assert_eq!((whole.print.deadband, whole.print.smoothing), print);
    assert_eq!(
        (whole.fine_tune.deadband, whole.fine_tune.smoothing),
        fine_tune
    );
}

/// A job's first result is the first look's zero-shot print, handed over once while the run is
/// set up, with fewer prints than the whole choice and no fine-tune chosen yet; the run's
/// zero-shot path is the one a run without it has.
#[test]
fn a_job_hands_over_its_first_look_before_the_whole_zero_shot_choice() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let mut firsts = Vec::new();
    let trainer = Trainer::with_pretrained_and_first_look(job(0.05), Some(&weights), &mut |f| {
        firsts.push((
            f.rollout.deposited.len(),
            f.rollout.metrics.composite_score_m,
            f.init.deadband,
            f.init.fine_tune_deadband,
            f.prints,
            f.of,
        ))
    })
    .unwrap();
    assert_eq!(firsts.len(), 1);
    let (deposited, composite_m, band, fine_band, prints, of) = firsts[0];
    assert!(deposited > 10 && composite_m.is_finite());
    assert!(band.is_some() && fine_band.is_none());
    assert!(0 < prints && prints < of, "{prints} of {of}");
    let plain = Trainer::with_pretrained(job(0.05), Some(&weights)).unwrap();
    let (a, b) = (trainer.zero_shot().unwrap(), plain.zero_shot().unwrap());
    assert_eq!(a.deposited, b.deposited);
    assert_eq!(trainer.init(), plain.init());
    assert!(trainer.init().fine_tune_deadband.is_some());
}

/// The nudged writer acts with a handedness: the same normal-offset rate whatever it
/// observes. Averaged with its mirror image that rate cancels exactly, so it prints its base
/// bit for bit (a zero action is the base, exactly); as it is, it moves off the base.
#[test]
fn the_writer_averaged_with_its_mirror_image_loses_its_handedness() {
    use trainer::env::evaluate_episode_with;
    let writer = NudgedWriter::new();
    let print = |mirror_averaged: bool| {
        let mut task = writer.task();
        let filter = trainer::ZeroShotFilter {
            deadband: 0.0,
            smoothing: 0.0,
            lag_turn: 1.0,
            mirror_averaged,
            steady_lag: false,
        };
        trainer::print_zero_shot(&mut task, &writer.policy, filter).unwrap();
        task.inner().printed().to_vec()
    };
    let mut base = writer.task();
    base.begin_evaluation();
    evaluate_episode_with(&mut base, |_| vec![0.0, 0.0]).unwrap();
    let base = base.inner().printed().to_vec();
    assert_eq!(print(true), base);
    assert_ne!(print(false), base);
}

/// The kept policy's final print is made both ways, as it is and averaged with its mirror
/// image, and the better by composite is the `policy` path. With zero episodes the kept
/// policy is the nudged writer, whose handedness drifts it off the line as it is; averaged it
/// prints the base, which is better, and the result says so.
#[test]
fn the_policy_path_is_the_better_of_the_kept_policy_and_its_mirror_average() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let outcome = |mirror_averaged_policy: bool| {
        let mut cfg = job(0.05);
        cfg.mirror_averaged_policy = mirror_averaged_policy;
        Trainer::with_pretrained(cfg, Some(&weights))
            .unwrap()
            .finish()
            .unwrap()
    };
    let (both, plain) = (outcome(true), outcome(false));
    assert!(!plain.policy_mirror_averaged);
    assert!(both.policy_mirror_averaged);
    assert!(both.policy.metrics.composite_score_m < plain.policy.metrics.composite_score_m);
    assert_ne!(both.policy.deposited, plain.policy.deposited);
    // everything else is the same run
    assert_eq!(both.baselines.len(), plain.baselines.len());
    for (a, b) in both.baselines.iter().zip(&plain.baselines) {
        assert_eq!(a.deposited, b.deposited, "{}", a.name);
    }
}

/// A policy fine-tuned from the writer starts from the score of the writer's best print, as it
/// is or averaged with its mirror image (the kept policy's final print is made both ways), and
/// trains the network as it is through that print's pair: with the nudged writer, the averaged
/// print (its base) scores below its drifting print through the same pair, and that is the
/// start's score; without the averaged prints, the writer's own.
#[test]
fn a_fine_tune_starts_from_the_writer_averaged_where_that_prints_better() {
    use trainer::env::evaluate_episode_with;
    let writer = NudgedWriter::new();
    let choose = |mirrorings: &[bool]| {
        let mut env = writer.task();
        trainer::choose_zero_shot_filter(
            &mut env,
            &writer.policy,
            &writer.cfg.residual,
            &[0.0],
            &[0.0],
            mirrorings,
            &[false],
            &[],
            None,
        )
        .unwrap()
    };
    let (both, plain) = (choose(&[false, true]), choose(&[false]));
    // the fine-tune's pair is the writer's own either way
    assert_eq!(both.fine_tune, plain.fine_tune);
    assert!(!both.fine_tune.mirror_averaged);
    let mut base = writer.task();
    base.begin_evaluation();
    evaluate_episode_with(&mut base, |_| vec![0.0, 0.0]).unwrap();
    let base_composite_m = base.inner().scored().1;
    assert_eq!(both.fine_tune_start_composite_m(), base_composite_m);
    assert!(plain.fine_tune_start_composite_m() > base_composite_m);
}

/// A tie between the policy and the zero-shot path goes to the policy, unless the run trained
/// no episode (its policy is the untrained writer): then to the zero-shot path. A lower score
/// wins either way.
#[test]
fn a_tie_goes_to_the_zero_shot_path_only_where_nothing_was_trained() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let outcome = Trainer::with_pretrained(job(0.05), Some(&weights))
        .unwrap()
        .finish()
        .unwrap();
    // the same print under three names, scored 1, 1 and 2 mm
    let scored = |name: &str, composite_m: f64| {
        let mut r = outcome.policy.clone();
        r.name = name.into();
        r.metrics.composite_score_m = composite_m;
        r
    };
    let policy = scored("policy", 1e-3);
    let mut others = vec![scored("follow-tangent", 2e-3), scored("pretrained", 1e-3)];
    let deliver = |others: &[trainer::Rollout], trained| {
        trainer::trainer::deliver_run(&policy, others, trained).controller
    };
    assert_eq!(deliver(&others, true), "policy");
    assert_eq!(deliver(&others, false), "pretrained");
    // a better zero-shot path wins, trained or not; a worse one loses either way
    others[1].metrics.composite_score_m = 0.5e-3;
    assert_eq!(deliver(&others, true), "pretrained");
    others[1].metrics.composite_score_m = 1.5e-3;
    assert_eq!(deliver(&others, false), "policy");
    // and the run itself, with zero episodes, delivers by that rule
    assert_eq!(
        outcome.delivered.controller,
        trainer::trainer::deliver_run(&outcome.policy, &outcome.baselines, false).controller
    );
}

/// With rivals, the zero-shot print's pair is the best composite among the pairs whose print
/// beats follow-lagged's on mean deviation, Hausdorff and ε, each strictly, and scores no worse
/// than follow-tangent's composite; the fine-tune's is still the best composite of all; with
/// no print passing both, both pairs are the best composite.
/// Without a band the nudged writer prints two different paths at smoothings 0 and 0.7; the
/// rival is made so that only the print of the smallest ε beats it, which is not the best
/// composite here, so the two rules choose different pairs.
#[test]
fn the_zero_shot_print_prefers_a_pair_that_beats_the_rival_on_all_three() {
    use trainer::{ZeroShotRivals, beats_on_all_three};
    let writer = NudgedWriter::new();
    let (bands, smoothings) = ([0.0], [0.0, 0.7]);
    let choose = |rivals: &ZeroShotRivals| writer.choose(&bands, &smoothings, Some(rivals));
    let prints: Vec<((f64, f64), pattern::metrics::Metrics)> = writer
        .print_each(&bands, &smoothings)
        .into_iter()
        .map(|p| (p.pair, p.metrics))
        .collect();
    let composite = |m: &pattern::metrics::Metrics| m.composite_score_m;
    let best_of = |list: Vec<&((f64, f64), pattern::metrics::Metrics)>| {
        list.into_iter()
            .min_by(|a, b| composite(&a.1).total_cmp(&composite(&b.1)))
            .unwrap()
            .0
    };
    let best_overall = best_of(prints.iter().collect());
    // the rival: worse than every print on mean deviation and Hausdorff, and on ε a hair
    // worse than the print of the smallest ε only
    let sharpest = prints
        .iter()
        .min_by(|a, b| a.1.curvature_error.total_cmp(&b.1.curvature_error))
        .unwrap();
    assert_ne!(
        sharpest.0, best_overall,
        "the set-up must tell the rules apart"
    );
    let mut rival = sharpest.1.clone();
    for p in &prints {
        rival.mean_deviation_m = rival.mean_deviation_m.max(p.1.mean_deviation_m * 1.001);
        rival.hausdorff_m = rival.hausdorff_m.max(p.1.hausdorff_m * 1.001);
    }
    rival.curvature_error *= 1.0 + 1e-9;
    let expected = best_of(
        prints
            .iter()
            .filter(|p| beats_on_all_three(&p.1, &rival))
            .collect(),
    );
    assert_eq!(expected, sharpest.0);
    let rivals = ZeroShotRivals {
        follow_lagged: rival.clone(),
        follow_tangent_composite_m: f64::INFINITY,
    };
    assert_eq!(choose(&rivals), (expected, best_overall, expected));
    // a follow-tangent that scores better than the sharpest print: the preference would cost
    // more than the base, so both pairs are the best composite
    let strict = ZeroShotRivals {
        follow_tangent_composite_m: composite(&sharpest.1) * (1.0 - 1e-9),
        ..rivals.clone()
    };
    assert_eq!(choose(&strict), (best_overall, best_overall, best_overall));
    // a follow-lagged nothing beats (a perfect print): both pairs are the best composite
    let mut perfect = rivals.clone();
    perfect.follow_lagged.mean_deviation_m = 0.0;
    perfect.follow_lagged.hausdorff_m = 0.0;
    perfect.follow_lagged.curvature_error = 0.0;
    assert_eq!(choose(&perfect), (best_overall, best_overall, best_overall));
}

/// A policy started from the writer keeps the writer's weights but explores with a fresh run's
/// σ, not the small one the writer's pretraining left it with; its evaluations (the mean) are
/// the writer's.
#[test]
fn a_fine_tune_from_the_writer_explores_with_a_fresh_runs_std() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = job(0.05);
    let weights = write_weights_with_std(dir.path(), &cfg, Some(0.05));
    let loaded = weights
        .learner(cfg.learner.clone(), &[(-1.0, 1.0), (-1.0, 1.0)], 0)
        .unwrap();
    let writer_sigma: Vec<f32> = Vec::try_from(loaded.net().sigma()).unwrap();
    assert!(
        writer_sigma.iter().all(|s| (s - 0.05).abs() < 1e-6),
        "{writer_sigma:?}"
    );
    let trainer = Trainer::with_pretrained(cfg.clone(), Some(&weights)).unwrap();
    assert_eq!(trainer.init().policy_init, InitKind::Pretrained);
    let sigma: Vec<f32> = Vec::try_from(trainer.learner().net().sigma()).unwrap();
    let fresh = cfg.learner.initial_std as f32;
    assert!(
        sigma.iter().all(|s| (s - fresh).abs() < 1e-6),
        "{sigma:?} against {fresh}"
    );
    // every other parameter is the writer's
    let names = trainer.learner().net().names().to_vec();
    for ((name, mine), theirs) in names
        .iter()
        .zip(trainer.learner().net().snapshot())
        .zip(loaded.net().snapshot())
    {
        if name != "sigma_param" {
            assert!(mine.equal(&theirs), "{name} differs from the writer's");
        }
    }
}

/// Through the value burn-in a policy started from the writer acts as the writer (every layer
/// but the value row of the head, and the input normalisation, held) while its critic learns,
/// where the writer's manifest asks for it (`fine_tune.critic_first`) and the job leaves it to
/// the writer, or the job asks for it; otherwise the critic's loss moves the shared layers, and
/// the policy. The result says which.
#[test]
fn a_fine_tune_holds_the_writer_still_while_its_critic_burns_in() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = job(0.05);
    cfg.episodes = 200;
    let plain = write_weights(dir.path(), &cfg);
    let holding_dir = tempfile::tempdir().unwrap();
    let holding = with_fine_tune_recipe(
        &plain,
        dir.path(),
        holding_dir.path(),
        FineTuneRecipe { critic_first: true },
    );
    let burn_in = cfg.learner.value_burn_in_steps;
    let trained = |weights: &Pretrained, critic_first: Option<bool>| {
        let mut cfg = cfg.clone();
        cfg.fine_tune_critic_first = critic_first;
        let mut trainer = Trainer::with_pretrained(cfg, Some(weights)).unwrap();
        assert_eq!(trainer.init().policy_init, InitKind::Pretrained);
        let writer = trainer.learner().net().snapshot();
        let writer_norm = trainer.learner().normaliser().clone();
        while trainer.learner().grad_steps() < 100 {
            trainer.run_episode().unwrap();
        }
        assert!(trainer.learner().grad_steps() < burn_in);
        let names = trainer.learner().net().names().to_vec();
        let now = trainer.learner().net().snapshot();
        let moved: Vec<String> = names
            .iter()
            .zip(&now)
            .zip(&writer)
            .filter(|((name, now), before)| {
                if name.starts_with("head.") {
                    // row 0 is V, the rows after it the means
                    let rows = now.size()[0];
                    !now.narrow(0, 1, rows - 1)
                        .equal(&before.narrow(0, 1, rows - 1))
                } else {
                    !now.equal(before)
                }
            })
            .map(|((name, _), _)| name.clone())
            .collect();
        let head = names.iter().position(|n| n == "head.weight").unwrap();
        let value_row_moved = !now[head].get(0).equal(&writer[head].get(0));
        (
            trainer.init().fine_tune_critic_first,
            moved,
            value_row_moved,
            // the reward scale is this target's own
            trainer.learner().normaliser().mean == writer_norm.mean
                && trainer.learner().normaliser().std == writer_norm.std,
        )
    };
    for (weights, asked) in [(&holding, None), (&plain, Some(true))] {
        let (reported, moved, value_row_moved, same_norm) = trained(weights, asked);
        assert_eq!(reported, Some(true), "asked {asked:?}");
        assert!(moved.is_empty(), "{moved:?} moved in the burn-in");
        assert!(value_row_moved, "the critic did not learn");
        assert!(same_norm, "the writer's input normalisation was replaced");
    }
    for (weights, asked) in [(&plain, None), (&holding, Some(false))] {
        let (reported, moved, _, same_norm) = trained(weights, asked);
        assert_eq!(reported, Some(false), "asked {asked:?}");
        assert!(
            !moved.is_empty() && !same_norm,
            "nothing held, yet nothing moved (asked {asked:?})"
        );
    }
}

/// The shipped writers' fine-tune recipes are the ones the held-out bench chose (BENCHMARKS.md
/// "The fine-tune recipe per writer"): neither holds its writer still while a job's critic
/// burns in (worse at 2 cm with the 2–5 cm writer, and no better at 8 and 10 cm with the
/// 6.5–10 cm one).
#[test]
fn the_shipped_writers_fine_tune_with_their_policy_free_to_move() {
    let writers = Writers::shipped().unwrap();
    for height_m in [0.03, 0.08] {
        let writer = writers.for_height(height_m).unwrap().manifest();
        assert!(writer.height_range_m[0] <= height_m && height_m <= writer.height_range_m[1]);
        assert!(
            !writer.fine_tune.critic_first,
            "{:?}",
            writer.height_range_m
        );
    }
}

/// `weights` (written to `source`) written again to `dir` with the fine-tune recipe `recipe`
/// in its manifest.
fn with_fine_tune_recipe(
    weights: &Pretrained,
    source: &std::path::Path,
    dir: &std::path::Path,
    recipe: FineTuneRecipe,
) -> Pretrained {
    std::fs::copy(source.join(WEIGHTS_FILE), dir.join(WEIGHTS_FILE)).unwrap();
    let mut manifest = weights.manifest().clone();
    manifest.fine_tune = recipe;
    std::fs::write(
        dir.join(MANIFEST_FILE),
        serde_json::to_vec_pretty(&manifest).unwrap(),
    )
    .unwrap();
    Pretrained::load_dir(dir).unwrap()
}

/// The base a zero-shot print also tries is the blend whose print (no writer) scores best among
/// those beating follow-lagged on all three measures and no worse than follow-tangent; none
/// where no blend is below follow-tangent's composite, and none without rivals.
#[test]
fn the_blend_base_tried_is_the_best_scoring_one_that_beats_both_rivals() {
    let writer = NudgedWriter::new();
    let task = writer.task();
    let env = task.inner();
    let turns = trainer::ZERO_SHOT_LAG_TURNS;
    let printed: Vec<(f64, pattern::metrics::Metrics)> = turns
        .iter()
        .map(|&a| {
            let mut base = env.clone();
            let reference = trainer::reference::TangentReference::new(env).with_lag_turn(a);
            trainer::reference::run_plan(
                &mut base,
                &reference,
                &trainer::reference::Plan::default(),
            );
            (a, base.metrics().unwrap())
        })
        .collect();
    // the blends print differently, so the choice among them says something
    assert!(printed[0].1.composite_score_m != printed[2].1.composite_score_m);
    // print_bases makes the same prints (on threads), in order, and leaves follow-tangent out
    let mut with_tangent = turns.to_vec();
    with_tangent.push(1.0);
    let bases = trainer::print_bases(env, &with_tangent);
    assert_eq!(
        bases.iter().map(|p| p.lag_turn).collect::<Vec<_>>(),
        turns.to_vec()
    );
    for (made, expected) in bases.iter().zip(&printed) {
        assert_eq!(made.metrics, expected.1);
        assert_eq!(made.composite_m, expected.1.composite_score_m);
    }
    let only = |a: f64| {
        bases
            .iter()
            .filter(|p| p.lag_turn == a)
            .cloned()
            .collect::<Vec<_>>()
    };
    let mut beaten = printed[0].1.clone();
    beaten.mean_deviation_m = 1.0;
    beaten.hausdorff_m = 1.0;
    beaten.curvature_error = 1e3;
    let rivals = |follow_tangent_composite_m: f64| trainer::ZeroShotRivals {
        follow_lagged: beaten.clone(),
        follow_tangent_composite_m,
    };
    let best = printed
        .iter()
        .min_by(|a, b| a.1.composite_score_m.total_cmp(&b.1.composite_score_m))
        .unwrap();
    assert_eq!(
        trainer::choose_lag_turn(&bases, Some(&rivals(1.0))),
        Some(best.0)
    );
    // a follow-lagged only the blends of lower ε beat: the best composite among those
    let worst_eps = printed
        .iter()
        .map(|p| p.1.curvature_error)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut partly = rivals(1.0);
    partly.follow_lagged.curvature_error = worst_eps;
    let best_beating = printed
        .iter()
        .filter(|p| p.1.curvature_error < worst_eps)
        .min_by(|a, b| a.1.composite_score_m.total_cmp(&b.1.composite_score_m))
        .unwrap();
    assert_eq!(
        trainer::choose_lag_turn(&bases, Some(&partly)),
        Some(best_beating.0)
    );
    // a follow-lagged no blend beats: the best composite still, where it is below follow-tangent's
    let mut unbeatable = rivals(1.0);
    unbeatable.follow_lagged.curvature_error = 0.0;
    assert_eq!(
        trainer::choose_lag_turn(&bases, Some(&unbeatable)),
        Some(best.0)
    );
    // no blend below follow-tangent's composite: follow-tangent alone
    assert_eq!(
        trainer::choose_lag_turn(&bases, Some(&rivals(0.5 * best.1.composite_score_m))),
        None
    );
    assert_eq!(trainer::choose_lag_turn(&bases, None), None);
    // follow-tangent itself is never a second base
    assert_eq!(trainer::choose_lag_turn(&[], Some(&rivals(1.0))), None);
    // a run's own base: the best composite where it is below follow-tangent's, else 1
    assert_eq!(trainer::choose_base_lag_turn(&bases, 1.0), best.0);
    assert_eq!(
        trainer::choose_base_lag_turn(&bases, best.1.composite_score_m),
        1.0,
        "a tie with follow-tangent keeps follow-tangent"
    );
    let margin = trainer::BASE_LAG_TURN_MARGIN;
    assert_eq!(
        trainer::choose_base_lag_turn(&bases, best.1.composite_score_m / margin * (1.0 + 1e-12)),
        best.0,
        "a blend just inside the margin is taken"
    );
    assert_eq!(
        trainer::choose_base_lag_turn(&bases, 0.999 * best.1.composite_score_m / margin),
        1.0,
        "one just outside it is not"
    );
    assert_eq!(trainer::choose_base_lag_turn(&only(0.25), 1.0), 0.25);
    assert_eq!(trainer::choose_base_lag_turn(&[], 1.0), 1.0);
    // The writer's second base: a follow-tangent writer's is choose_lag_turn's pick.
    let second = trainer::second_zero_shot_lag_turn;
    let r = rivals(1.0);
    assert_eq!(second(1.0, &bases, Some(&r)), Some(best.0));
    assert_eq!(
        second(1.0, &bases, Some(&rivals(0.5 * best.1.composite_score_m))),
        None
    );
    // A writer trained on a blend: the best of the other blends, never its own, ...
    let other_best = printed
        .iter()
        .filter(|p| p.0 != best.0)
        .min_by(|a, b| a.1.composite_score_m.total_cmp(&b.1.composite_score_m))
        .unwrap();
    assert_eq!(second(best.0, &bases, Some(&r)), Some(other_best.0));
    // ... and follow-tangent where no other blend is picked
    assert_eq!(second(0.25, &only(0.25), Some(&r)), Some(1.0));
    assert_eq!(
        second(0.25, &bases, Some(&rivals(0.5 * best.1.composite_score_m))),
        Some(1.0)
    );
    assert_eq!(second(0.25, &bases, None), None);
}

/// Outside the writer's heights (these weights: 2–10 cm) a job still gets the writer's
/// zero-shot print, and its policy trains from scratch; the reason names the heights. Any
/// other misfit gives no zero-shot print.
#[test]
fn outside_the_writers_heights_the_zero_shot_print_is_made_and_the_policy_trains_from_scratch() {
    let dir = tempfile::tempdir().unwrap();
    let weights = write_weights(dir.path(), &job(0.05));
    let low = job(0.015);
    assert!(weights.fits(&low).is_err());
    let trainer = Trainer::with_pretrained(low, Some(&weights)).unwrap();
    let init = trainer.init();
    assert!(init.zero_shot);
    assert!(trainer.zero_shot().is_some());
    assert_eq!(init.policy_init, InitKind::Scratch);
    let reason = init.reason.as_deref().unwrap();
    assert!(
        reason.contains("heights 2.0–10.0 cm")
            && reason.contains("1.5 cm")
            && reason.contains("zero-shot"),
        "{reason}"
    );
    assert!(init.deadband.is_some() && init.lag_turn.is_some());
    assert_eq!(init.fine_tune_deadband, None);
    assert_eq!(init.fine_tune_lag_turn, None);
    // the policy is a fresh one on the run's own base (chosen from its base prints), not the
    // writer's filters
    assert_eq!(trainer.config().residual.deadband, 0.0);
    assert_eq!(Some(trainer.config().residual.lag_turn), init.base_lag_turn);
    // another misfit as well: no zero-shot print
    let mut other = job(0.015);
    other.env.dof = vec![Dof::Vx, Dof::Vy, Dof::Vz];
    let trainer = Trainer::with_pretrained(other, Some(&weights)).unwrap();
    assert!(!trainer.init().zero_shot);
    assert!(trainer.zero_shot().is_none());
}

/// At 2 cm the snapshot's contact lies 40 µm beside the lead-in's line (the thread lays on the
/// nozzle's own line: printing's `tests/steady_lag.rs`), and on the snapshot's lag every
/// controller lays a line that far beside the target: the shipped writer there, which lost to
/// follow-lagged on the line by 0.04 µm of mean deviation. Its own base is now printed on the
/// steady lag too; on a line that print is chosen, lies nearer the target than follow-lagged's
/// on mean deviation, Hausdorff and ε, and a fine-tune from it acts on that base.
#[test]
fn at_2_cm_the_zero_shot_line_is_printed_on_the_steady_lag_and_beats_follow_lagged() {
    use printing::baselines::{self, Baseline};
    let writers = Writers::shipped().unwrap();
    let weights = writers.for_height(0.02).unwrap();
    // the `line` preset's 8 cm
    let mut cfg = job(0.02);
    cfg.env.target = pattern::Polyline::new(vec![[0.0, 0.0], [0.08, 0.0]]).unwrap();
    cfg.env.max_steps = max_steps_for(0.08, cfg.env.control_period_s);
    let mut lagged = trainer::PrintingEnv::new(cfg.env.clone()).unwrap();
    baselines::run(&mut lagged, Baseline::FollowLagged, cfg.follow_speed_m_s);
    let lagged = lagged.metrics().unwrap();
    let trainer = Trainer::with_pretrained(cfg, Some(weights)).unwrap();
    let init = trainer.init();
    assert_eq!(init.steady_lag, Some(true), "{init:?}");
    let zero = &trainer.zero_shot().unwrap().metrics;
    assert!(
        trainer::beats_on_all_three(zero, &lagged),
        "zero-shot {zero:?}\nfollow-lagged {lagged:?}"
    );
    assert_eq!(
        Some(trainer.config().residual.steady_lag),
        init.fine_tune_steady_lag
    );
}
