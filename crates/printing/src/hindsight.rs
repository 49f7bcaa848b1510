//! Hindsight relabelling for the residual task (design note on learning, §5): every print is a
//! perfect demonstration of itself. A noisy roll-out on one target lays some curve P; taken as a
//! new target, P is written by the very same nozzle path. This module turns that path into the
//! residual actions that produce it *on P's own reference*, replays them from the same stabilised
//! thread and records the observations the policy would see while writing P: supervised pairs
//! (observation, action) with no critic.
//!
//! - [`noisy_print`]: one whole print of a residual task with a policy plus smooth noise (an
//!   Ornstein–Uhlenbeck process per action, seeded), returning what was laid and where the
//!   nozzle went after every control step.
//! - [`relabel`]: P as the target (placed like any target, the nozzle path moved with it), the
//!   inversion of the follow-tangent reference — at each decision's end the plan time τ and
//!   normal offset n whose goal is the recorded nozzle position, found by bisection on the
//!   along-tangent error — and the closed-loop replay: the action moves the replayed tracker from
//!   where it is to that (τ, n), clamped to the action bounds, so clamping never accumulates. A
//!   demonstration whose replay lays P worse than `max_deviation_lags`·lag (mean deviation) is
//!   refused (`None`).
//!
//! Actions are in units of the task's bounds ([−1, 1]), the generalist's action space.

use crate::PrintingError;
use crate::env::Environment;
use crate::reference::{Plan, TangentReference};
use crate::residual::{ResidualEnv, undo_deadband, undo_smoothing};
use pattern::Polyline;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Settings of the noisy prints and the relabelling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelabelSettings {
    /// Standard deviation of the noise added to each action, in units of its bound.
    pub noise_std: f64,
    /// Correlation time of the noise, s.
    pub noise_correlation_s: f64,
    /// A replay laying its target worse than this many lags (mean deviation) is no
    /// demonstration.
    pub max_deviation_lags: f64,
}

/// What one noisy print laid.
#[derive(Debug, Clone, PartialEq)]
pub struct NoisyPrint {
    /// The printed curve, in the simulator's frame.
    pub printed_m: Vec<[f64; 2]>,
    /// The nozzle (x, y) after each control step (the first entry: the snapshot).
    pub nozzle_m: Vec<[f64; 2]>,
    /// The observations of the print against the task's own target, one per decision (their
    /// spread off the target is what a policy meets, where a relabelled print has none).
    pub observations: Vec<Vec<f64>>,
}

/// A relabelled demonstration: the observations of writing a print as its own target and the
/// actions (in units of the bounds) that wrote it.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// One observation per decision.
    pub observations: Vec<Vec<f64>>,
    /// The action taken at each, in [−1, 1].
    pub actions: Vec<Vec<f64>>,
    /// The replay's mean deviation from the relabelled target, m.
    pub mean_deviation_m: f64,
    /// The task's lag length, m.
    pub lag_m: f64,
}

/// One whole print of `task` (from its snapshot) acting `policy(observation)` (in units of the
/// bounds) plus the seeded noise.
pub fn noisy_print(
    task: &ResidualEnv,
    settings: &RelabelSettings,
    seed: u64,
    policy: &mut dyn FnMut(&[f64]) -> Vec<f64>,
) -> Result<NoisyPrint, PrintingError> {
    let mut env = task.clone();
    env.inner_mut().set_recording(true);
    env.begin_evaluation();
    let bounds = env.action_bounds();
    if bounds.len() != 2 {
        return Err(PrintingError::config(
            "env.dof",
            "hindsight relabelling inverts the plane reference only (vx, vy without vz)",
        ));
    }
    let decision_s = task.config().decision_steps as f64 * task.inner().config().control_period_s;
    let rho = (-decision_s / settings.noise_correlation_s.max(1e-9)).exp();
    let innovation = (1.0 - rho * rho).sqrt() * settings.noise_std;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(11);
    let mut noise = vec![0.0; bounds.len()];
    for v in noise.iter_mut() {
        let x: f64 = StandardNormal.sample(&mut rng);
        *v = settings.noise_std * x;
    }
    let mut obs = env.reset()?;
    let mut observations = Vec::new();
    loop {
        let mean = policy(&obs);
        observations.push(obs.clone());
        let action: Vec<f64> = bounds
            .iter()
            .zip(mean.iter().zip(&noise))
            .map(|((_, hi), (m, e))| (m + e).clamp(-1.0, 1.0) * hi)
            .collect();
        let step = env.step(&action)?;
        obs = step.obs;
        if step.end.is_some() {
            break;
        }
        for v in noise.iter_mut() {
            let x: f64 = StandardNormal.sample(&mut rng);
            *v = rho * *v + innovation * x;
        }
    }
    let nozzle_m = env
        .inner()
        .recording()
        .expect("recording was switched on")
        .nozzle
        .iter()
        .map(|r| [r[1], r[2]])
        .collect();
    Ok(NoisyPrint {
        printed_m: env.inner().printed().to_vec(),
        nozzle_m,
        observations,
    })
}

/// The plan time τ near `guess` whose goal lies level with `nozzle` across the reference's
/// smoothed tangent, and the normal offset that then reaches it: (τ, n).
pub fn invert_reference(reference: &TangentReference, nozzle: [f64; 2], guess: f64) -> (f64, f64) {
    let along = |tau: f64| {
        let (g, t) = reference.goal(tau);
        (nozzle[0] - g[0]) * t[0] + (nozzle[1] - g[1]) * t[1]
    };
    let across = |tau: f64| {
        let (g, t) = reference.goal(tau);
        -(nozzle[0] - g[0]) * t[1] + (nozzle[1] - g[1]) * t[0]
    };
    // Walk one control step of plan time at a time towards the sign change (the goal moves
    // forward with τ, so the along error falls), then bisect.
    let (mut a, mut fa) = (guess, along(guess));
    if fa == 0.0 {
        return (a, across(a));
    }
    let dir = fa.signum();
    let mut bracket = None;
    for _ in 0..40 {
        let b = a + dir;
        let fb = along(b);
        if fb.signum() != fa.signum() {
            bracket = Some((a, b));
            break;
        }
        (a, fa) = (b, fb);
    }
    let Some((mut lo, mut hi)) = bracket else {
        return (a, across(a));
    };
    let f_lo = along(lo);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if along(mid).signum() == f_lo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let tau = 0.5 * (lo + hi);
    (tau, across(tau))
}

/// Relabel `print` (laid by `task`) as its own target: the demonstration, or `None` when the
/// print is too short to be a target or its replay does not lay it (see the module doc).
pub fn relabel(
    task: &ResidualEnv,
    print: &NoisyPrint,
    settings: &RelabelSettings,
    seed: u64,
) -> Result<Option<Demonstration>, PrintingError> {
    let Ok(printed) = Polyline::new(print.printed_m.clone()) else {
        return Ok(None);
    };
    let printed = printed.deduplicated(1e-6);
    if printed.len() < 2 || printed.length_m() < 5e-3 {
        return Ok(None);
    }
    let base = task.inner();
    let env = base.with_target(printed.clone(), base.config().max_steps);
    // The placement rotates and moves the print; the nozzle path goes with it.
    let tangent = printed.tangent_at_m(0.0);
    let (sin, cos) = (-tangent[1].atan2(tangent[0])).sin_cos();
    let origin = printed.point_at_m(0.0);
    let start = env.target().point_at_m(0.0);
    let nozzle: Vec<[f64; 2]> = print
        .nozzle_m
        .iter()
        .map(|p| {
            let d = [p[0] - origin[0], p[1] - origin[1]];
            [
                start[0] + cos * d[0] - sin * d[1],
                start[1] + sin * d[0] + cos * d[1],
            ]
        })
        .collect();
    let mut replay = ResidualEnv::new(env, task.config().clone(), Plan::default(), seed)?;
    replay.begin_evaluation();
    let bounds = replay.action_bounds();
    let (rate_bound, progress_bound) = (bounds[0].1, bounds[1].1);
    let decision_steps = task.config().decision_steps;
    let dt = replay.inner().config().control_period_s;
    let limit = replay.normal_limit_m();
    let mut obs = replay.reset()?;
    let mut observations = Vec::new();
    let mut actions = Vec::new();
    let last = nozzle.len() - 1;
    loop {
        let now = replay.inner().steps();
        let aim = (now + decision_steps).min(last);
        let tracker = replay.tracker();
        let (tau, n) = invert_reference(
            replay.reference(),
            nozzle[aim],
            tracker.tau + decision_steps as f64,
        );
        let n = n.clamp(-limit, limit);
        let steps = decision_steps as f64;
        let progress = ((tau - tracker.tau) / steps - 1.0).clamp(-progress_bound, progress_bound);
        let rate = ((n - tracker.normal_offset_m) / (steps * dt)).clamp(-rate_bound, rate_bound);
        // the commands that give these through the task's smoothing and dead band
        let (deadband, smoothing) = (task.config().deadband, task.config().smoothing);
        let last = replay.last_residual();
        let rate = undo_smoothing(rate, last[0], bounds[0], smoothing);
        let progress = undo_smoothing(progress, last[1], bounds[1], smoothing);
        let rate = undo_deadband(rate, bounds[0], deadband);
        let progress = undo_deadband(progress, bounds[1], deadband);
        observations.push(obs);
        actions.push(vec![rate / rate_bound, progress / progress_bound]);
        let step = replay.step(&[rate, progress])?;
        obs = step.obs;
        if step.end.is_some() {
            break;
        }
    }
    let Ok(metrics) = replay.inner().metrics() else {
        return Ok(None);
    };
    let lag_m = replay.reference().lag_length_m();
    if replay.inner().sim_failure().is_some()
        || metrics.mean_deviation_m.is_nan()
        || metrics.mean_deviation_m > settings.max_deviation_lags * lag_m
    {
        return Ok(None);
    }
    Ok(Some(Demonstration {
        observations,
        actions,
        mean_deviation_m: metrics.mean_deviation_m,
        lag_m,
    }))
}
