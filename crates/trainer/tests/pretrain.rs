//! The pretraining run: N episodes, a checkpoint, then M more give exactly what N + M episodes
//! straight give (every validation, the kept policy); the untrained policy scores 1 (it is
//! follow-tangent exactly); a configuration that differs from the checkpoint's is refused; a run
//! started from a writer's weights validates and keeps them first.

use trainer::generalist::{PretrainConfig, Pretrainer};
use trainer::pretrained::Pretrained;
use trainer::{EnvConfig, TrainError};

fn config(episodes: usize) -> PretrainConfig {
    let mut env = EnvConfig::straight_line(0.05, 0.05).unwrap();
    env.min_height_m = 0.01;
    env.max_height_m = 0.125;
    let mut cfg = PretrainConfig::defaults(env, 5);
    cfg.heights_m = vec![0.05];
    cfg.curves_per_height = 2;
    cfg.validation_per_height = 1;
    cfg.episodes = episodes;
    cfg.eval_every = 3;
    cfg.learner.batch_size = 16;
    cfg.learner.buffer_min_steps = 40;
    cfg.learner.buffer_max_steps = 400;
    cfg.learner.hidden_sizes = vec![16, 16];
    cfg.learner.value_burn_in_steps = 10;
    cfg
}

/// The learner's own parameters, as values.
fn learner_values(run: &Pretrainer) -> Vec<Vec<f32>> {
    run.learner()
        .net()
        .snapshot()
        .iter()
        .map(|t| Vec::<f32>::try_from(t.flatten(0, -1)).unwrap())
        .collect()
}

fn validations(run: &Pretrainer) -> Vec<(usize, u64)> {
    run.reports()
        .iter()
        .map(|r| (r.episode, r.validation_ratio.to_bits()))
        .collect()
}

#[test]
fn a_resumed_pretraining_equals_a_straight_one_and_the_base_scores_one() {
    let mut straight = Pretrainer::new(config(9)).unwrap();
    assert_eq!(
        straight.validate().unwrap(),
        1.0,
        "untrained = follow-tangent"
    );
    while !straight.is_done() {
        straight.run_episode().unwrap();
    }

    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("checkpoint");
    let mut first = Pretrainer::new(config(6)).unwrap();
    while !first.is_done() {
        first.run_episode().unwrap();
    }
    first.save_checkpoint(&checkpoint).unwrap();
    let mut resumed = Pretrainer::load_checkpoint(config(9), &checkpoint).unwrap();
    assert_eq!(resumed.episodes_done(), 6);
    while !resumed.is_done() {
        resumed.run_episode().unwrap();
    }
    assert_eq!(validations(&resumed), validations(&straight));
    assert_eq!(
        resumed.best_ratio().to_bits(),
        straight.best_ratio().to_bits()
    );
    assert_eq!(resumed.best_episode(), straight.best_episode());

    let mut other = config(9);
    other.curves_per_height = 3;
    match Pretrainer::load_checkpoint(other, &checkpoint) {
        Err(TrainError::Checkpoint { message, .. }) => {
            assert!(message.contains("differ"), "{message}")
        }
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("a different configuration resumed"),
    }
}

/// The hindsight regression runs once before the first episode: one validated report per
/// round, with the demonstrations it regressed on; the cloned policy does not read its last
/// action; the learner keeps the normalisation fitted to the prints; a checkpoint taken after it
/// resumes without running it again and goes on exactly as the straight run does.
#[test]
fn the_hindsight_regression_clones_relabelled_prints_once_and_resumes_exactly() {
    let mut cfg = config(4);
    cfg.hindsight.prints_per_task = 2;
    cfg.hindsight.epochs = 3;
    cfg.hindsight.gains = vec![1.0, 0.5];
    let mut straight = Pretrainer::new(cfg.clone()).unwrap();
    assert!(straight.hindsight_pending());
    let mut prints = 0;
    let reports = straight
        .run_hindsight(&mut |done, _| prints = done)
        .unwrap();
    assert_eq!(
        prints,
        2 * 2,
        "two prints of each of the two training curves"
    );
    assert_eq!(reports.len(), 1);
    let report = &reports[0];
    assert_eq!((report.episode, report.hindsight_round), (0, Some(0)));
    assert!(report.demonstrations >= 1, "{report:?}");
    assert!(
        report
            .regression_loss
            .is_some_and(|l| l.is_finite() && l < 1.0)
    );
    assert!(matches!(report.gain, Some(g) if g == 1.0 || g == 0.5));
    assert_eq!(straight.reports(), reports.as_slice());
    assert!(!straight.hindsight_pending());
    assert!(straight.run_hindsight(&mut |_, _| {}).unwrap().is_empty());
    // the first layer reads nothing of the last action
    let entries = straight.env().task(0).last_action_entries().unwrap();
    let first = straight.learner().net().params()[0].shallow_clone();
    for c in entries {
        let column = first.narrow(1, c as i64, 1).abs().sum(tch::Kind::Float);
        assert_eq!(column.double_value(&[]), 0.0, "column {c}");
    }
    // the normalisation is the prints' (not the identity), and stays so when learning starts
    let norm = straight.learner().normaliser().clone();
    assert!(norm.std.iter().any(|s| (s - 1.0).abs() > 1e-6));

    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("checkpoint");
    straight.save_checkpoint(&checkpoint).unwrap();
    let mut resumed = Pretrainer::load_checkpoint(cfg, &checkpoint).unwrap();
    assert!(!resumed.hindsight_pending());
    while !straight.is_done() {
        straight.run_episode().unwrap();
    }
    while !resumed.is_done() {
        resumed.run_episode().unwrap();
    }
    assert_eq!(validations(&resumed), validations(&straight));
    assert_eq!(straight.learner().normaliser().std, norm.std);
    assert_eq!(straight.learner().normaliser().mean, norm.mean);
}

#[test]
fn bad_hindsight_settings_are_refused_by_name() {
    let field = |edit: &dyn Fn(&mut PretrainConfig)| {
        let mut cfg = config(1);
        cfg.hindsight.prints_per_task = 1;
        edit(&mut cfg);
        match cfg.validate() {
            Err(TrainError::InvalidConfig { field, .. }) => field,
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(
        field(&|c| c.hindsight.noise_std = 1.5),
        "hindsight.noise_std"
    );
    assert_eq!(field(&|c| c.hindsight.epochs = 0), "hindsight.epochs");
    assert_eq!(field(&|c| c.hindsight.gains = vec![]), "hindsight.gains");
    assert_eq!(
        field(&|c| c.hindsight.learning_rate = -1.0),
        "hindsight.learning_rate"
    );
}

/// After training, each dead band is tried on the kept policy on the validation curves: one
/// report per band, in increasing order; the one at the residual's own band (0) revalidates the
/// kept policy exactly; the best is kept (never worse than the kept policy); the learner's own
/// policy is left as it was; a band outside [0, 1) is refused by name; a checkpoint resumes
/// with other bands to try.
#[test]
fn the_dead_bands_are_tried_on_the_kept_policy_and_the_best_is_kept() {
    let mut cfg = config(9);
    cfg.deadbands = vec![0.5, 0.0, 0.2];
    let mut run = Pretrainer::new(cfg.clone()).unwrap();
    while !run.is_done() {
        run.run_episode().unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    run.save_checkpoint(&dir.path().join("checkpoint")).unwrap();
    let kept = run.best_ratio();
    let before = learner_values(&run);
    let reports = run.choose_deadband().unwrap();
    let bands: Vec<f64> = reports.iter().map(|r| r.deadband.unwrap()).collect();
    assert_eq!(bands, vec![0.0, 0.2, 0.5]);
    assert_eq!(reports[0].validation_ratio.to_bits(), kept.to_bits());
    let best = reports
        .iter()
        .map(|r| r.validation_ratio)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(run.best_ratio(), best);
    assert!(run.best_ratio() <= kept);
    let chosen = reports
        .iter()
        .find(|r| r.validation_ratio == best)
        .unwrap()
        .deadband
        .unwrap();
    assert_eq!(run.deadband(), chosen);
    assert!((0..run.env().tasks().len()).all(|i| run.env().task(i).config().deadband == chosen));
    let after = learner_values(&run);
    assert_eq!(before, after, "the learner's own policy is untouched");

    let mut other = cfg.clone();
    other.deadbands = vec![0.1];
    let resumed = Pretrainer::load_checkpoint(other, &dir.path().join("checkpoint")).unwrap();
    assert_eq!(resumed.episodes_done(), 9);

    let mut bad = cfg;
    bad.deadbands = vec![0.0, 1.0];
    match Pretrainer::new(bad) {
        Err(e) => assert!(e.to_string().contains("deadbands"), "{e}"),
        Ok(_) => panic!("a dead band of 1 was accepted"),
    }
}

fn values_of(tensors: &[tch::Tensor]) -> Vec<Vec<f32>> {
    tensors
        .iter()
        .map(|t| Vec::<f32>::try_from(t.flatten(0, -1)).unwrap())
        .collect()
}

/// A run started from the shipped writer (`ropetrick pretrain --init`): its policy is the
/// writer's, every tensor and the normalisation; it is validated at episode 0 and kept, as it
/// beats the base on this curve; training goes on from it and never keeps anything worse.
/// Weights of another network, and a run already under way, are refused by name.
#[test]
fn a_run_started_from_a_writer_validates_and_keeps_it_first() {
    let writer = Pretrained::shipped().unwrap();
    let mut cfg = config(3);
    cfg.learner.hidden_sizes = writer.manifest().network.hidden_sizes.clone();
    cfg.heights_m = vec![0.02];
    let mut run = Pretrainer::new(cfg.clone()).unwrap();
    let report = run.start_from(&writer).unwrap();
    assert_eq!(report.episode, 0);
    assert_eq!(run.reports().len(), 1);
    let writer_values = values_of(&writer.tensors());
    assert_eq!(learner_values(&run), writer_values);
    assert_eq!(run.learner().normaliser(), writer.normaliser());
    assert_eq!(
        run.validate().unwrap().to_bits(),
        report.validation_ratio.to_bits(),
        "the report is the writer's own validation"
    );
    // the writer lays this 2 cm validation curve better than follow-tangent (its own
    // validation set: 0.555), so it is the kept policy
    assert!(report.validation_ratio < 1.0, "{}", report.validation_ratio);
    assert_eq!(run.best_ratio(), report.validation_ratio);
    assert_eq!(run.best_episode(), Some(0));
    let (kept, norm) = run.best();
    let kept: Vec<tch::Tensor> = kept.into_iter().map(|(_, t)| t).collect();
    assert_eq!(values_of(&kept), writer_values);
    assert_eq!(norm, writer.normaliser());
    let start = run
        .started_from()
        .expect("the run records its starting writer")
        .clone();
    assert_eq!(start.weights_sha256, writer.manifest().weights_sha256);
    assert_eq!(start.height_range_m, writer.manifest().height_range_m);
    assert!(run.keeps_starting_writer());
    while !run.is_done() {
        run.run_episode().unwrap();
    }
    assert!(run.best_ratio() <= report.validation_ratio);
    assert_eq!(
        run.keeps_starting_writer(),
        run.best_ratio() == report.validation_ratio,
        "the writer is kept exactly while no later policy validated better"
    );
    // a resumed run knows which writer it started from
    let dir = tempfile::tempdir().unwrap();
    run.save_checkpoint(dir.path()).unwrap();
    let resumed = Pretrainer::load_checkpoint(cfg.clone(), dir.path()).unwrap();
    assert_eq!(resumed.started_from(), Some(&start));
    assert_eq!(resumed.keeps_starting_writer(), run.keeps_starting_writer());

    let refused = |result: Result<_, TrainError>| match result {
        Err(TrainError::InvalidConfig { field, reason }) => {
            assert_eq!(field, "init");
            reason
        }
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("accepted"),
    };
    let mut small = Pretrainer::new(config(3)).unwrap();
    let reason = refused(small.start_from(&writer));
    assert!(reason.contains("network"), "{reason}");
    let mut under_way = Pretrainer::new(cfg).unwrap();
    under_way.run_episode().unwrap();
    let reason = refused(under_way.start_from(&writer));
    assert!(reason.contains("before its first episode"), "{reason}");
}
