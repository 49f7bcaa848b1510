//! The pretraining run: N episodes, a checkpoint, then M more give exactly what N + M episodes
//! straight give (every validation, the kept policy); the untrained policy scores 1 (it is
//! follow-tangent exactly); a configuration that differs from the checkpoint's is refused.

use trainer::generalist::{PretrainConfig, Pretrainer};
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
