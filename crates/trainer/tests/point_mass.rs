//! V-RACER learns the cheap point-mass reaching task within a small budget.

use trainer::env::{Environment, evaluate_episode, train_episode};
use trainer::point_mass::PointMass;
use trainer::{NetworkKind, Vracer, VracerConfig};

/// Fixed evaluation starts (corners and edges of the start square).
const STARTS: [[f64; 2]; 6] = [
    [0.9, 0.9],
    [-0.9, 0.5],
    [0.3, -0.8],
    [-0.6, -0.6],
    [0.8, 0.0],
    [0.0, -0.9],
];

fn cheap_config() -> VracerConfig {
    VracerConfig {
        batch_size: 64,
        buffer_min_steps: 800,
        buffer_max_steps: 8192,
        learning_rate: 1e-3,
        gamma: 0.95,
        hidden_sizes: vec![64, 64],
        ..VracerConfig::default()
    }
}

/// Mean deterministic return over the fixed starts.
fn eval(learner: &Vracer) -> f64 {
    STARTS
        .iter()
        .map(|s| {
            evaluate_episode(&mut PointMass::new(0).with_start(*s), learner)
                .unwrap()
                .episode_return
        })
        .sum::<f64>()
        / STARTS.len() as f64
}

#[test]
fn vracer_learns_to_reach_the_goal() {
    tch::set_num_threads(1);
    let reference = PointMass::new(0);
    let optimal: f64 = STARTS
        .iter()
        .map(|s| reference.optimal_return(*s))
        .sum::<f64>()
        / STARTS.len() as f64;
    let idle: f64 = STARTS
        .iter()
        .map(|s| reference.rollout_return(*s, |_| [0.0, 0.0]))
        .sum::<f64>()
        / STARTS.len() as f64;
    let mut env = PointMass::new(1);
    let mut learner = Vracer::new(
        cheap_config(),
        NetworkKind::Mlp,
        env.obs_dim(),
        &env.action_bounds(),
        7,
    )
    .unwrap();
    let before = eval(&learner);
    let mut best = f64::NEG_INFINITY;
    for episode in 0..300 {
        train_episode(&mut env, &mut learner).unwrap();
        if episode % 20 == 19 {
            let r = eval(&learner);
            best = best.max(r);
            println!(
                "episode {episode}: eval {r:.4} (optimal {optimal:.4}, idle {idle:.4}) beta {:.3} sigma {:.3} far {:.3}",
                learner.beta(),
                learner.mean_sigma(),
                learner.buffer().far_fraction()
            );
        }
    }
    // Stated target: the deterministic policy closes at least 90% of the gap between standing
    // still and the optimal return.
    let closed = (best - idle) / (optimal - idle);
    println!("before {before:.4}, best {best:.4}, gap closed {closed:.3}");
    assert!(closed >= 0.9, "closed only {closed:.3} of the gap");
}
