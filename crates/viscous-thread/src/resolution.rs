//! Resolution: whether a run's numerics resolve what the thread lays on the plate. Owns the
//! pattern-agnostic measures of a deposit (laying speed, size, turning rate: for a steady coil
//! they are U_c = ΩR, R and Ω/2π; they also apply to folds and meanders) and the still-nozzle
//! convergence study of a parameter set against its own 2× finer numerics
//! ([`SimParams::refined`]), which BENCHMARKS.md's convergence table and the tests use; and the
//! steady deposit of a still nozzle ([`steady_deposit`]: coil radius, laying speed, frequency),
//! the thread's own scales that printability advice compares a target with.

use crate::analysis::{CoilMeasurement, measure_coil};
use crate::sim::turning_angle;
use crate::{DepositedPoint, NozzlePose, SimError, SimParams, Simulation};

/// What a stretch of deposit looks like, whatever its shape.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DepositMeasure {
    /// Deposited arc length per second, m/s (U_c for a coil).
    pub laying_speed_m_s: f64,
    /// RMS distance of the points from their centroid, m (R for a centred coil).
    pub radius_of_gyration_m: f64,
    /// Total absolute turning angle per second over 2π, Hz (the coil frequency for a coil;
    /// a fold turning back and forth counts each turn-around as half a turn).
    pub turning_frequency_hz: f64,
    /// Median turning angle per deposited point, rad (how finely the deposit is sampled).
    pub median_turn_rad: f64,
    /// Points measured.
    pub points: usize,
}

/// Measure the points deposited at t ≥ `from_t_s`; `None` with fewer than 8 points or no
/// elapsed time.
pub fn measure_deposit(points: &[DepositedPoint], from_t_s: f64) -> Option<DepositMeasure> {
    let pts: Vec<&DepositedPoint> = points.iter().filter(|p| p.t_s >= from_t_s).collect();
    let n = pts.len();
    if n < 8 {
        return None;
    }
    let elapsed = pts[n - 1].t_s - pts[0].t_s;
    if elapsed.is_nan() || elapsed <= 0.0 {
        return None;
    }
    let length: f64 = pts
        .windows(2)
        .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
        .sum();
    let nf = n as f64;
    let (cx, cy) = (
        pts.iter().map(|p| p.x_m).sum::<f64>() / nf,
        pts.iter().map(|p| p.y_m).sum::<f64>() / nf,
    );
    let gyration = (pts
        .iter()
        .map(|p| (p.x_m - cx).powi(2) + (p.y_m - cy).powi(2))
        .sum::<f64>()
        / nf)
        .sqrt();
    let mut turns: Vec<f64> = pts
        .windows(3)
        .filter_map(|w| {
            turning_angle(
                [w[0].x_m, w[0].y_m],
                [w[1].x_m, w[1].y_m],
                [w[2].x_m, w[2].y_m],
            )
        })
        .collect();
    let total_turn: f64 = turns.iter().sum();
    let median_turn_rad = if turns.is_empty() {
        0.0
    } else {
        let mid = turns.len() / 2;
        *turns.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    Some(DepositMeasure {
        laying_speed_m_s: length / elapsed,
        radius_of_gyration_m: gyration,
        turning_frequency_hz: total_turn / (2.0 * std::f64::consts::PI * elapsed),
        median_turn_rad,
        points: n,
    })
}

/// One still-nozzle run of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRun {
    /// The deposit over the measuring window, or why there is none (the run's typed error, or
    /// too few points).
    pub measure: Result<DepositMeasure, String>,
    /// The circle fit over the same window (meaningful when its residual is small).
    pub coil: Option<CoilMeasurement>,
    /// Mean number of vertices in the solve.
    pub mean_vertices: f64,
    /// Accepted steps.
    pub steps: u64,
}

/// Largest relative difference allowed between a run and its 2× finer self (the and
/// BENCHMARKS.md's bar: 5%).
pub const CONVERGENCE_TOLERANCE: f64 = 0.05;

/// A parameter set at one height against its 2× finer numerics.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvergenceStudy {
    /// Nozzle height, m.
    pub height_m: f64,
    /// The run with the given numerics.
    pub given: StudyRun,
    /// The run with `refined(2.0)` numerics.
    pub finer: StudyRun,
    /// |given − finer| / finer for laying speed, radius of gyration and turning frequency,
    /// when both runs measured a deposit.
    pub relative_differences: Option<[f64; 3]>,
}

impl ConvergenceStudy {
    /// Whether all three measures agree within [`CONVERGENCE_TOLERANCE`].
    pub fn converged(&self) -> bool {
        self.relative_differences
            .is_some_and(|d| d.iter().all(|&x| x <= CONVERGENCE_TOLERANCE))
    }
}

/// Run `params` with a still nozzle at `height_m` for `duration_s`, measuring the deposit laid
/// at t ≥ `window_from_s`.
pub fn study_run(
    params: SimParams,
    height_m: f64,
    duration_s: f64,
    window_from_s: f64,
) -> StudyRun {
    let outcome = Simulation::new(params, NozzlePose::at_height(height_m)).and_then(|mut sim| {
        let result = sim.advance([0.0; 5], duration_s);
        result.map(|()| sim)
    });
    match outcome {
        Ok(sim) => {
            let deposited = sim.deposited();
            let stats = sim.stats();
            StudyRun {
                measure: measure_deposit(&deposited, window_from_s)
                    .ok_or_else(|| "fewer than 8 points deposited in the window".to_string()),
                coil: measure_coil(&deposited, window_from_s),
                mean_vertices: stats.mean_active_nodes,
                steps: stats.steps,
            }
        }
        Err(e) => StudyRun {
            measure: Err(summary(&e)),
            coil: None,
            mean_vertices: f64::NAN,
            steps: 0,
        },
    }
}

/// A few words on why a run stopped, for a table cell.
pub fn summary(e: &SimError) -> String {
    match e {
        SimError::Breakup { t_s, .. } => format!("pinched off at {t_s:.2} s"),
        SimError::UnderResolved { t_s, .. } => format!("refused as under-resolved at {t_s:.2} s"),
        SimError::NotSlender { t_s, .. } => format!("refused as not slender at {t_s:.2} s"),
        other => other.to_string(),
    }
}

/// The convergence study of `params` at `height_m`: the run as given against `refined(2.0)`.
/// The two runs go on two threads.
pub fn convergence_study(
    params: &SimParams,
    height_m: f64,
    duration_s: f64,
    window_from_s: f64,
) -> ConvergenceStudy {
    let finer_params = params.refined(2.0);
    let (given, finer) = std::thread::scope(|s| {
        let finer = s.spawn(|| study_run(finer_params, height_m, duration_s, window_from_s));
        let given = study_run(*params, height_m, duration_s, window_from_s);
        (given, finer.join().expect("the finer run does not panic"))
    });
    let relative_differences = match (&given.measure, &finer.measure) {
        (Ok(a), Ok(b)) => {
            let rel = |x: f64, y: f64| (x - y).abs() / y.abs();
            Some([
                rel(a.laying_speed_m_s, b.laying_speed_m_s),
                rel(a.radius_of_gyration_m, b.radius_of_gyration_m),
                rel(a.turning_frequency_hz, b.turning_frequency_hz),
            ])
        }
        _ => None,
    };
    ConvergenceStudy {
        height_m,
        given,
        finer,
        relative_differences,
    }
}

/// How long the still thread settles before it is measured, s: the coil's centre stops drifting after 6–10 s at 1–10 cm (measured on ribe-2006: the
/// circle fit's residual falls under 5%), as BENCHMARKS.md's U_c table's 12 s does.
pub const STEADY_SETTLE_S: f64 = 10.0;
/// How long the steady deposit is measured, s.
pub const STEADY_WINDOW_S: f64 = 6.0;

/// What a still nozzle lays once the thread is steady: the scales a target is written at.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SteadyDeposit {
    /// Nozzle height, m.
    pub height_m: f64,
    /// The coil's radius R: the circle fit's when the deposit is a clean coil (fit residual
    /// under 20%), else the deposit's radius of gyration (a fold or a meander), m.
    pub coil_radius_m: f64,
    /// Whether the deposit is a clean coil (the circle fit holds).
    pub coiling: bool,
    /// Laying speed U_c: deposited arc length per second, m/s.
    pub laying_speed_m_s: f64,
    /// Turning frequency (the coil frequency Ω/2π for a coil), Hz.
    pub frequency_hz: f64,
    /// Mean radius of the thread on the plate, m.
    pub thread_radius_m: f64,
}

/// Hold the nozzle still at `height_m` (the thread starts at the plate), let it settle for
/// [`STEADY_SETTLE_S`], and measure what it lays over the next [`STEADY_WINDOW_S`]. The
/// simulator's own refusals (breakup, under-resolved, not slender) come back as they are.
pub fn steady_deposit(
    params: SimParams,
    height_m: f64,
) -> Result<SteadyDeposit, SteadyDepositError> {
    let mut sim = Simulation::new(params, NozzlePose::at_height(height_m))?;
    sim.advance([0.0; 5], STEADY_SETTLE_S + STEADY_WINDOW_S)?;
    let deposited = sim.deposited();
    let measure =
        measure_deposit(&deposited, STEADY_SETTLE_S).ok_or(SteadyDepositError::TooFewPoints)?;
    let coil = measure_coil(&deposited, STEADY_SETTLE_S).filter(|c| c.residual_rel < 0.20);
    let window: Vec<&DepositedPoint> = deposited
        .iter()
        .filter(|p| p.t_s >= STEADY_SETTLE_S)
        .collect();
    let thread_radius_m = window.iter().map(|p| p.radius_m).sum::<f64>() / window.len() as f64;
    Ok(SteadyDeposit {
        height_m,
        coil_radius_m: coil.map_or(measure.radius_of_gyration_m, |c| c.radius_m),
        coiling: coil.is_some(),
        laying_speed_m_s: measure.laying_speed_m_s,
        frequency_hz: measure.turning_frequency_hz,
        thread_radius_m,
    })
}

/// A few words on why [`steady_deposit`] has no measurement, for a table cell.
pub fn summary_of(e: &SteadyDepositError) -> String {
    match e {
        SteadyDepositError::Simulation(e) => summary(e),
        other => other.to_string(),
    }
}

/// Why [`steady_deposit`] has no measurement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SteadyDepositError {
    /// The simulator stopped (its typed error).
    #[error(transparent)]
    Simulation(#[from] SimError),
    /// The thread laid fewer than 8 points in the window.
    #[error("the still thread laid fewer than 8 points in {STEADY_WINDOW_S} s")]
    TooFewPoints,
}
