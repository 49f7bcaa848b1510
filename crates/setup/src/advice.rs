//! Printability advice, before any training: a target's smallest features (`pattern::features`)
//! against the scales the thread lays at the spec's height and fluid (the steady coil radius
//! R(h) and laying speed U_c(h), measured by the simulator with the nozzle held still:
//! `viscous_thread::resolution::steady_deposit`), the nozzle's speed bound against U_c, and the
//! expected print time. Each problem is a warning with a height or a scale that would work;
//! nothing here refuses a job.
//!
//! The measurements are cached per parameter set and height for the life of the process (a
//! server measures each fluid and height once; one takes 0.05–1 s).

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

use jobs::JobSpec;
use pattern::Target;
use pattern::features::{TargetFeatures, target_features};
use serde::{Deserialize, Serialize};
use viscous_thread::SimParams;
use viscous_thread::resolution::{SteadyDeposit, steady_deposit};

use crate::{SetupError, sim_params};

/// Heights the advice measures when it looks for one that would work, m (those inside the
/// spec's `nozzle.min_height_m`..`max_height_m`).
pub const ADVICE_HEIGHTS_M: [f64; 10] = [
    0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.07, 0.10, 0.125,
];
/// A feature is writable when it is at least this many coil radii across (suggestions aim for
/// it; the warning fires below 1 R).
pub const FEATURE_MARGIN: f64 = 1.1;
/// The nozzle must be able to move this much faster than the thread lays to lay it straight
/// (the printing task's lead-in runs at 1.2 U_c).
pub const SPEED_MARGIN: f64 = 1.2;
/// Wall time the search for a working height may take, s: a first request for a new fluid
/// measures up to ten heights (about 2 s for the reference oil); an odd fluid that runs slowly
/// gets no height suggestion rather than holding the server (later requests hit the cache).
pub const HEIGHT_SEARCH_BUDGET_S: f64 = 10.0;
/// A corner sharper than this is laid rounded (its turn, rad: 100°).
pub const SHARP_CORNER_RAD: f64 = 100.0 * std::f64::consts::PI / 180.0;

/// What the thread lays at one height with the nozzle held still: the coil radius R(h)
/// (`coil_radius_m`), the laying speed U_c(h), the frequency, whether it coils, the thread's
/// radius on the plate.
pub type ThreadScales = SteadyDeposit;

/// One piece of advice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdviceWarning {
    /// What kind: `feature-smaller-than-coil`, `sharp-corner`, `speed-below-laying-speed`,
    /// `thread-not-steady`.
    pub code: String,
    /// The spec field it is about (`target`, `nozzle.max_speed_m_s`, `nozzle.height_m`).
    pub field: String,
    /// The advice in words, with the figures.
    pub message: String,
    /// A nozzle height that would work, m, when one of the measured heights does.
    pub suggested_height_m: Option<f64>,
    /// A width to fit the target to that would work at this height, m; only one whose scaled
    /// target still fits the machine's bed.
    pub suggested_fit_width_m: Option<f64>,
    /// A speed bound that would work at this height, m/s.
    pub suggested_max_speed_m_s: Option<f64>,
}

/// Printability of a spec's target at its height, fluid and nozzle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrintabilityAdvice {
    /// Nozzle height, m.
    pub height_m: f64,
    /// The thread's scales there; `None` when the simulator could not lay a steady thread
    /// (`warnings` says why).
    pub thread: Option<ThreadScales>,
    /// The target's smallest features, seen at the coil radius (at 1 mm when unmeasured).
    pub features: TargetFeatures,
    /// The nozzle's speed bound, m/s.
    pub max_speed_m_s: f64,
    /// Target length over the speed it is laid at (the smaller of U_c and the bound), s.
    pub expected_print_time_s: Option<f64>,
    /// The warnings, most important first; empty when the target looks printable.
    pub warnings: Vec<AdviceWarning>,
}

type ScalesCache = Mutex<HashMap<String, Result<ThreadScales, String>>>;

fn cache() -> &'static ScalesCache {
    static CACHE: OnceLock<ScalesCache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The thread's scales at `height_m` for `params`, measured once per process and cached. The
/// error is the simulator's reason in words.
pub fn thread_scales(params: &SimParams, height_m: f64) -> Result<ThreadScales, String> {
    // Debug prints every float exactly (shortest round trip), so equal keys are equal runs.
    let key = format!("{params:?}@{height_m:?}");
    if let Some(hit) = cache().lock().map(|c| c.get(&key).cloned()).ok().flatten() {
        return hit;
    }
    let measured = steady_deposit(*params, height_m).map_err(|e| e.to_string());
    if let Ok(mut c) = cache().lock() {
        c.insert(key, measured.clone());
    }
    measured
}

/// Advice for `spec` (normalised here) and its loaded `target`.
pub fn printability(spec: &JobSpec, target: &Target) -> Result<PrintabilityAdvice, SetupError> {
    let spec = spec
        .clone()
        .normalised()
        .map_err(|e| SetupError::new(e.field, e.reason))?;
    let params = sim_params(&spec)?;
    let [bed_x_m, bed_y_m, _] = crate::machine_profile(&spec)?.bed_size_m;
    let bed_m = [bed_x_m, bed_y_m];
    let nozzle = &spec.nozzle;
    let height_m = nozzle.height_m;
    let max_speed_m_s = nozzle.max_speed_m_s;
    let mut warnings = Vec::new();
    let ladder: Vec<f64> = ADVICE_HEIGHTS_M
        .iter()
        .copied()
        .filter(|h| (nozzle.min_height_m..=nozzle.max_height_m).contains(h) && *h != height_m)
        .collect();
    // The highest measured height (the fastest to print at) where `works` holds.
    let started = std::time::Instant::now();
    let best_height = |works: &dyn Fn(&ThreadScales) -> bool| {
        ladder
            .iter()
            .rev()
            .take_while(|_| started.elapsed().as_secs_f64() < HEIGHT_SEARCH_BUDGET_S)
            .filter_map(|&h| thread_scales(&params, h).ok())
            .find(|s| works(s))
            .map(|s| s.height_m)
    };

    let thread = match thread_scales(&params, height_m) {
        Ok(s) => Some(s),
        Err(reason) => {
            warnings.push(AdviceWarning {
                code: "thread-not-steady".into(),
                field: "nozzle.height_m".into(),
                message: format!(
                    "The simulator cannot lay a steady thread of this fluid at {}: {reason}",
                    cm(height_m)
                ),
                suggested_height_m: best_height(&|_| true),
                suggested_fit_width_m: None,
                suggested_max_speed_m_s: None,
            });
            None
        }
    };
    let scale_m = thread.map_or(1e-3, |s| s.coil_radius_m);
    let features = target_features(&target.curve, scale_m);

    if let Some(t) = thread {
        let r = t.coil_radius_m;
        if let Some(smallest) = features.smallest_feature_m().filter(|&f| f < r) {
            let what = if features.narrowest_gap_m == Some(smallest) {
                format!(
                    "its narrowest gap ({} across, between {} and {} along the curve)",
                    mm(smallest),
                    mm(features.narrowest_gap_at_m[0]),
                    mm(features.narrowest_gap_at_m[1])
                )
            } else {
                format!(
                    "its tightest bend (radius {} at {} along the curve)",
                    mm(smallest),
                    mm(features.smallest_radius_at_m)
                )
            };
            // The uniform scale that makes the feature writable, where the bed can hold it:
            // a hair-thin gap would otherwise ask for a drawing kilometres wide.
            let factor = FEATURE_MARGIN * r / smallest;
            let fit = (target.width_m > 0.0
                && target.width_m * factor <= bed_m[0]
                && target.height_m * factor <= bed_m[1])
                .then_some(target.width_m * factor);
            let height = best_height(&|s| FEATURE_MARGIN * s.coil_radius_m <= smallest);
            warnings.push(AdviceWarning {
                code: "feature-smaller-than-coil".into(),
                field: "target".into(),
                message: format!(
                    "The target's smallest feature is {what}, smaller than the coil radius \
                     R = {} the thread lays at {}: it cannot be written there. {}",
                    mm(r),
                    cm(height_m),
                    suggestion(height, fit, bed_m)
                ),
                suggested_height_m: height,
                suggested_fit_width_m: fit,
                suggested_max_speed_m_s: None,
            });
        }
        if features.sharpest_corner_rad > SHARP_CORNER_RAD {
            warnings.push(AdviceWarning {
                code: "sharp-corner".into(),
                field: "target".into(),
                message: format!(
                    "The sharpest corner turns {:.0}° (at {} along the curve): the thread lays it \
                     rounded, to about the coil radius R = {}",
                    features.sharpest_corner_rad.to_degrees(),
                    mm(features.sharpest_corner_at_m),
                    mm(r)
                ),
                suggested_height_m: None,
                suggested_fit_width_m: None,
                suggested_max_speed_m_s: None,
            });
        }
        if max_speed_m_s < SPEED_MARGIN * t.laying_speed_m_s {
            let height = best_height(&|s| SPEED_MARGIN * s.laying_speed_m_s <= max_speed_m_s);
            let speed = SPEED_MARGIN * t.laying_speed_m_s;
            warnings.push(AdviceWarning {
                code: "speed-below-laying-speed".into(),
                field: "nozzle.max_speed_m_s".into(),
                message: format!(
                    "The nozzle's speed bound {} is below {SPEED_MARGIN} x the laying speed \
                     U_c = {} at {}: the thread piles up in coils instead of laying a straight \
                     line. Raise nozzle.max_speed_m_s to {}{}",
                    speed_text(max_speed_m_s),
                    speed_text(t.laying_speed_m_s),
                    cm(height_m),
                    speed_text(speed),
                    height.map_or(String::new(), |h| format!(
                        ", or lower the nozzle to {}",
                        cm(h)
                    ))
                ),
                suggested_height_m: height,
                suggested_fit_width_m: None,
                suggested_max_speed_m_s: Some(speed),
            });
        }
    }
    let expected_print_time_s =
        thread.map(|t| target.length_m / t.laying_speed_m_s.min(max_speed_m_s));
    Ok(PrintabilityAdvice {
        height_m,
        thread,
        features,
        max_speed_m_s,
        expected_print_time_s,
        warnings,
    })
}

fn suggestion(height_m: Option<f64>, fit_width_m: Option<f64>, bed_m: [f64; 2]) -> String {
    let mut parts = Vec::new();
    if let Some(h) = height_m {
        parts.push(format!("lower the nozzle to {}", cm(h)));
    }
    if let Some(w) = fit_width_m {
        parts.push(format!("fit the target to {} wide (fit.width_m)", mm(w)));
    }
    if parts.is_empty() {
        format!(
            "No measured height writes it, nor does any scale that fits the {} x {} bed: \
             widen the feature in the drawing.",
            mm(bed_m[0]),
            mm(bed_m[1])
        )
    } else {
        format!("To write it, {}.", parts.join(", or "))
    }
}

fn mm(m: f64) -> String {
    let v = m * 1e3;
    if m.abs() >= 0.1 {
        format!("{v:.0} mm")
    } else if v.abs() >= 1.0 || v == 0.0 {
        format!("{v:.1} mm")
    } else {
        // Under a millimetre, two significant digits: a 0.05 mm gap is not "0.0 mm".
        let decimals = (1.0 - v.abs().log10().floor()).clamp(1.0, 6.0) as usize;
        format!("{v:.decimals$} mm")
    }
}

fn cm(m: f64) -> String {
    format!("{:.1} cm", m * 100.0)
}

fn speed_text(m_s: f64) -> String {
    format!("{:.2} cm/s", m_s * 100.0)
}
