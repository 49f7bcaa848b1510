//! A short training run on the printing environment beats the uncontrolled `follow` baseline on
//! the paper's straight line (h = 7 cm, default fluid, vx and vy bounded by 5 cm/s).

use trainer::{EnvConfig, NetworkKind, TrainConfig, Trainer, VracerConfig};

#[test]
fn vracer_beats_follow_on_the_straight_line() {
    let cfg = TrainConfig {
        env: EnvConfig::straight_line(0.05, 0.05).unwrap(),
        learner: VracerConfig {
            batch_size: 128,
            buffer_min_steps: 2048,
            learning_rate: 3e-4,
            ..VracerConfig::default()
        },
        network: NetworkKind::Mlp,
        episodes: 50,
        seed: 1,
        eval_every: 5,
        torch_threads: Some(1),
        follow_speed_m_s: 0.005,
        algorithm: trainer::Algorithm::Vracer,
        action: trainer::ActionKind::Absolute,
        base: trainer::BaseKind::FollowTangent,
        refine: trainer::RefineConfig::default(),
        residual: trainer::ResidualConfig::default(),
        init: trainer::InitKind::Scratch,
    };
    let mut trainer = Trainer::new(cfg.clone()).unwrap();
    for _ in 0..cfg.episodes {
        trainer.run_episode().unwrap();
    }
    let outcome = trainer.finish().unwrap();
    let policy = outcome.policy.metrics.mean_deviation_m;
    let follow = outcome.baselines[0].metrics.mean_deviation_m;
    println!(
        "policy {policy:.3e} m, follow {follow:.3e} m, best episode {:?}",
        outcome.best_episode
    );
    // Stated bound: at least twice as close to the line as the uncontrolled printer.
    assert!(
        policy < 0.5 * follow,
        "policy {policy:.3e} m vs follow {follow:.3e} m"
    );
    assert!(
        outcome.best_episode.is_some(),
        "the kept policy is a trained one"
    );
}
