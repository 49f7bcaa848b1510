//! Short training runs on the printing environment beat the uncontrolled `follow` baseline on
//! the paper's straight line (h = 7 cm, default fluid, vx and vy bounded by 5 cm/s).

use trainer::{EnvConfig, NetworkKind, TrainConfig, Trainer, VracerConfig};

/// Seeds of the three runs: one 50-episode run is a single draw (measured on this task: 0.25 to
/// 7.6 mm over seeds 1–4), so the claim is about the median run.
const SEEDS: [u64; 3] = [1, 2, 3];

#[test]
fn vracer_beats_follow_on_the_straight_line() {
    let mut policies = Vec::new();
    let mut follow = f64::NAN;
    for seed in SEEDS {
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
            seed,
            eval_every: 5,
            torch_threads: Some(1),
            follow_speed_m_s: 0.005,
            algorithm: trainer::Algorithm::Vracer,
            action: trainer::ActionKind::Absolute,
            base: trainer::BaseKind::FollowTangent,
            refine: trainer::RefineConfig::default(),
            residual: trainer::ResidualConfig::default(),
            init: trainer::InitKind::Scratch,
            base_lag_turns: Vec::new(),
            mirror_averaged_policy: false,
            fine_tune_critic_first: None,
        };
        let mut trainer = Trainer::new(cfg.clone()).unwrap();
        for _ in 0..cfg.episodes {
            trainer.run_episode().unwrap();
        }
        let outcome = trainer.finish().unwrap();
        let policy = outcome.policy.metrics.mean_deviation_m;
        follow = outcome.baselines[0].metrics.mean_deviation_m;
        println!(
            "seed {seed}: policy {policy:.3e} m, follow {follow:.3e} m, best episode {:?}",
            outcome.best_episode
        );
        assert!(
            outcome.best_episode.is_some(),
            "seed {seed}: the kept policy is a trained one"
        );
        policies.push(policy);
    }
    policies.sort_by(f64::total_cmp);
    let median = policies[policies.len() / 2];
    // Stated bound: the median run at least twice as close to the line as the uncontrolled
    // printer.
    assert!(
        median < 0.5 * follow,
        "median policy {median:.3e} m vs follow {follow:.3e} m ({policies:?})"
    );
}
