//! A recorded path replayed open loop: without noise it lays its own print again; with 5%
//! multiplicative noise the prints scatter around the noiseless one, and the same seed gives
//! the same study.

use printing::baselines::{self, Baseline};
use printing::robustness::{commands_of, noise_study};
use printing::{EnvConfig, PrintingEnv};

fn follow_tangent_on_a_bend() -> (PrintingEnv, Vec<[f64; 5]>, f64, f64) {
    // A 3 cm arc of 2 cm radius at the default 7 cm height.
    let mut cfg = EnvConfig::straight_line(0.03, 0.05).unwrap();
    cfg.target = pattern::Polyline::new(
        (0..=60)
            .map(|i| {
                let a = 1.5 * i as f64 / 60.0;
                [0.02 * a.sin(), 0.02 * (1.0 - a.cos())]
            })
            .collect(),
    )
    .unwrap();
    let mut env = PrintingEnv::new(cfg).unwrap();
    baselines::run(&mut env, Baseline::FollowTangent, 0.005);
    let m = env.metrics().unwrap();
    let nozzle = env.recording().unwrap().nozzle.clone();
    let commands = commands_of(&nozzle);
    assert_eq!(commands.len() + 1, nozzle.len());
    (env, commands, m.mean_deviation_m, m.hausdorff_m)
}

#[test]
fn a_noiseless_replay_lays_the_recorded_print_and_noise_spreads_it() {
    let (mut env, commands, deviation, hausdorff) = follow_tangent_on_a_bend();
    let same = noise_study(&mut env, &commands, 1, 0.0, 0);
    assert_eq!(same.runs, 1, "{:?}", same.failed);
    let d = same.mean_deviation_m.unwrap().mean;
    let h = same.hausdorff_m.unwrap().mean;
    assert!(
        (d - deviation).abs() <= 1e-3 * deviation,
        "{d} against {deviation}"
    );
    assert!(
        (h - hausdorff).abs() <= 1e-3 * hausdorff,
        "{h} against {hausdorff}"
    );

    let noisy = noise_study(&mut env, &commands, 6, 0.05, 7);
    assert_eq!(noisy.runs + noisy.failed.len(), 6);
    assert!(noisy.runs >= 5, "{:?}", noisy.failed);
    let spread = noisy.mean_deviation_m.unwrap();
    assert!(spread.sd > 0.0 && spread.min < spread.max, "{spread:?}");
    // Noise can help or hurt a single print (BENCHMARKS.md: the sine's mean moves down), so
    // the claim is that the prints scatter around the noiseless one, not that they are worse:
    // every noisy print differs from it, and 5% speed noise keeps them within half its
    // deviation on average.
    assert!(
        spread.min != deviation && spread.max != deviation,
        "{spread:?} against the noiseless {deviation}"
    );
    assert!(
        (spread.mean - deviation).abs() < 0.5 * deviation,
        "{spread:?} against the noiseless {deviation}"
    );
    assert_eq!(noisy.deposits.len(), noisy.runs);
    assert!(
        noisy
            .deposits
            .iter()
            .all(|d| d.len() >= 10 && d.len() <= 600)
    );

    let again = noise_study(&mut env, &commands, 6, 0.05, 7);
    assert_eq!(again, noisy, "same seed, same study");
}
