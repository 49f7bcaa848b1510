//! Robustness of a nozzle path to action noise (the seed paper's Fig. 5C): the recorded path
//! is replayed open loop, as a printer runs its G-code, with every velocity component of every
//! control step multiplied by (1 + σ ε), ε standard normal from a seeded stream, and each print
//! is scored against the target. Zero noise replays the path's own print.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::env::Environment;
use crate::task::PrintingEnv;

/// Most points kept per noisy deposit in a study (enough to draw it; the metrics use them all).
const DEPOSIT_POINTS_KEPT: usize = 600;

/// Mean and spread of one metric over the noisy prints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Mean over the runs.
    pub mean: f64,
    /// Sample standard deviation over the runs (0 for one run).
    pub sd: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    /// `None` for no values.
    fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Some(Spread {
            mean,
            sd: var.sqrt(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// A path replayed with multiplicative action noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseStudy {
    /// σ: the relative standard deviation of the noise on each velocity component.
    pub relative_noise: f64,
    /// The noise stream's seed.
    pub seed: u64,
    /// Prints that finished and could be scored.
    pub runs: usize,
    /// Prints the simulator stopped (their typed errors, in words).
    pub failed: Vec<String>,
    /// Mean deviation from the target over the runs, m (`None` when no run was scored).
    pub mean_deviation_m: Option<Spread>,
    /// Hausdorff distance to the target over the runs, m.
    pub hausdorff_m: Option<Spread>,
    /// Composite shape score over the runs, m.
    pub composite_score_m: Option<Spread>,
    /// Each run's deposit [x, y] (m), in the placed target's frame, thinned to at most 600
    /// points.
    pub deposits: Vec<Vec<[f64; 2]>>,
}

/// The velocity commands that reproduce a recorded nozzle path: rows [t, x, y, z, φ, θ], the
/// first at the episode's start and one after each control step (as the environment records
/// them), give one command per step, the pose difference over the time difference.
pub fn commands_of(nozzle: &[[f64; 6]]) -> Vec<[f64; 5]> {
    nozzle
        .windows(2)
        .map(|w| {
            let dt = w[1][0] - w[0][0];
            let mut v = [0.0; 5];
            for k in 0..5 {
                v[k] = if dt > 0.0 {
                    (w[1][k + 1] - w[0][k + 1]) / dt
                } else {
                    0.0
                };
            }
            v
        })
        .collect()
}

/// Replay `commands` from the environment's snapshot `runs` times with noise `relative_noise`
/// (seeded by `seed`), scoring each print. The environment ends an episode as it always does
/// (the target's length laid, or its step budget); a replay whose commands run out first ends
/// there. Recording is switched off.
pub fn noise_study(
    env: &mut PrintingEnv,
    commands: &[[f64; 5]],
    runs: usize,
    relative_noise: f64,
    seed: u64,
) -> NoiseStudy {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    env.set_recording(false);
    let (mut deviation, mut hausdorff, mut composite) = (Vec::new(), Vec::new(), Vec::new());
    let mut deposits = Vec::new();
    let mut failed = Vec::new();
    for _ in 0..runs {
        if let Err(e) = env.reset() {
            failed.push(e.to_string());
            continue;
        }
        for v in commands {
            let mut noisy = *v;
            for c in &mut noisy {
                let e: f64 = StandardNormal.sample(&mut rng);
                *c *= 1.0 + relative_noise * e;
            }
            if env.step_velocity(noisy).end.is_some() {
                break;
            }
        }
        let (metrics, score) = env.scored();
        match (metrics, env.sim_failure()) {
            (Ok(m), None) => {
                deviation.push(m.mean_deviation_m);
                hausdorff.push(m.hausdorff_m);
                composite.push(score);
                let printed = env.printed();
                let stride = printed.len().div_ceil(DEPOSIT_POINTS_KEPT).max(1);
                deposits.push(printed.iter().step_by(stride).copied().collect());
            }
            (_, Some(why)) => failed.push(why.to_string()),
            (Err(e), None) => failed.push(e.to_string()),
        }
    }
    NoiseStudy {
        relative_noise,
        seed,
        runs: deviation.len(),
        failed,
        mean_deviation_m: Spread::of(&deviation),
        hausdorff_m: Spread::of(&hausdorff),
        composite_score_m: Spread::of(&composite),
        deposits,
    }
}
