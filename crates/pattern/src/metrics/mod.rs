//! Printed curve P against target T: the paper's reward (−∫|x_T(S) − x_P(S)| dS at equal arc
//! length S), distances (Fréchet and Hausdorff on the polylines as given, RMS), curvature κ(S), its coherence
//! (scipy's definition), elastic alignment of the curvatures (fdasrsf's), the paper's curvature
//! error ε, printing time and the dimensionless speed v*.
//!
//! Which metrics are invariant under a rigid motion of P alone: the curvature-based ones
//! (coherence, SRVF distances, ε, relative curvature error) and the lengths. Positional ones
//! (reward, deviations, Fréchet, Hausdorff) change with P's placement, as they should; they are
//! invariant when the same rigid motion moves both curves.

pub mod coherence;
pub mod curvature;
pub mod distance;
pub mod srvf;

pub use coherence::{Coherence, coherence};
pub use curvature::curvature_uniform;
pub use srvf::{Alignment, pairwise_align};

use crate::{PatternError, Polyline};
use serde::{Deserialize, Serialize};

/// ∫ over [0, h] of |a + (b − a)·t/h| dt, exactly (closed form of ∫ sqrt(At² + Bt + C)).
fn segment_abs_integral(a: [f64; 2], b: [f64; 2], h: f64) -> f64 {
    if h <= 0.0 {
        return 0.0;
    }
    // d(t) = a + v t, t in [0, h]
    let v = [(b[0] - a[0]) / h, (b[1] - a[1]) / h];
    let vv = v[0] * v[0] + v[1] * v[1];
    let na = a[0].hypot(a[1]);
    let nb = b[0].hypot(b[1]);
    // Nearly constant difference: the trapezoid is exact to round-off.
    if vv * h * h <= 1e-24 * (na * na + nb * nb).max(1e-300) {
        return 0.5 * (na + nb) * h;
    }
    let speed = vv.sqrt();
    // |d(t)| = speed · sqrt((t − t0)² + e²), t0 = −a·v/|v|², e = |a × v| / |v|²
    let t0 = -(a[0] * v[0] + a[1] * v[1]) / vv;
    let e = (a[0] * v[1] - a[1] * v[0]).abs() / vv;
    let prim = |u: f64| {
        let r = (u * u + e * e).sqrt();
        0.5 * (u * r
            + if e > 0.0 {
                e * e * (u / e).asinh()
            } else {
                0.0
            })
    };
    speed * (prim(h - t0) - prim(-t0))
}

/// ∫ over [0, h] of |a + (b − a)·t/h|² dt, exactly.
fn segment_sq_integral(a: [f64; 2], b: [f64; 2], h: f64) -> f64 {
    let dot = |p: [f64; 2], q: [f64; 2]| p[0] * q[0] + p[1] * q[1];
    h * (dot(a, a) + dot(a, b) + dot(b, b)) / 3.0
}

/// Walk the sub-intervals of [s0, s1] between the vertices of both curves, calling
/// `f(d_start, d_end, length)` with the difference T − P at each end. Sub-intervals on a target
/// bridge are skipped when `skip_bridges`; the walked length is returned.
fn walk_common(
    target: &Polyline,
    printed: &Polyline,
    s0: f64,
    s1: f64,
    skip_bridges: bool,
    mut f: impl FnMut([f64; 2], [f64; 2], f64),
) -> f64 {
    if !(s1 > s0) {
        return 0.0;
    }
    let ct = target.cumulative_m();
    let cp = printed.cumulative_m();
    let mut it = ct.partition_point(|&c| c <= s0);
    let mut ip = cp.partition_point(|&c| c <= s0);
    let mut s = s0;
    let mut walked = 0.0;
    let diff = |s: f64| {
        let t = target.point_at_m(s);
        let p = printed.point_at_m(s);
        [t[0] - p[0], t[1] - p[1]]
    };
    let mut d_prev = diff(s);
    while s < s1 {
        let nt = ct.get(it).copied().unwrap_or(f64::INFINITY);
        let np = cp.get(ip).copied().unwrap_or(f64::INFINITY);
        let next = nt.min(np).min(s1);
        if nt <= next {
            it += 1;
        }
        if np <= next {
            ip += 1;
        }
        if next <= s {
            continue;
        }
        let d_next = diff(next);
        let h = next - s;
        if !(skip_bridges && target.is_bridge_at_m(0.5 * (s + next))) {
            f(d_prev, d_next, h);
            walked += h;
        }
        d_prev = d_next;
        s = next;
    }
    walked
}

/// ∫_{s0}^{s1} |target(S) − printed(S)| dS, both at equal arc length S and linearly
/// interpolated (exact for the two polylines; the reward is minus this). Beyond its length a
/// curve stays at its end point. Zero when s1 ≤ s0.
pub fn deviation_integral(target: &Polyline, printed: &Polyline, s0_m: f64, s1_m: f64) -> f64 {
    let mut acc = 0.0;
    walk_common(target, printed, s0_m.max(0.0), s1_m, false, |a, b, h| {
        acc += segment_abs_integral(a, b, h)
    });
    acc
}

/// Discrete Fréchet distance between the vertex sequences (O(n·m) time, O(m) memory). The
/// recursion runs on squared distances (max/min commute with the square root).
pub fn discrete_frechet(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let d2 =
        |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]);
    let m = b.len();
    let mut prev = vec![0.0_f64; m];
    let mut cur = vec![0.0_f64; m];
    for (i, &p) in a.iter().enumerate() {
        for j in 0..m {
            let dij = d2(p, b[j]);
            cur[j] = if i == 0 && j == 0 {
                dij
            } else if i == 0 {
                cur[j - 1].max(dij)
            } else if j == 0 {
                prev[0].max(dij)
            } else {
                prev[j].min(prev[j - 1]).min(cur[j - 1]).max(dij)
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1].sqrt()
}

/// Options of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricOptions {
    /// Welch segment length for the coherence, samples (scipy's `nperseg`).
    pub coherence_segment: usize,
    /// Arc-length step of the curvature samples (None: the common length / 1023, i.e. 1024
    /// samples, or the coarser curve's mean vertex spacing if larger, and at most the common
    /// length / 63). Fréchet and Hausdorff do not depend on it: they are on the curves as given.
    pub curvature_step_m: Option<f64>,
    /// σ of the Gaussian smoothing of κ, in steps.
    pub curvature_smoothing_steps: f64,
    /// Exponent p of the curvature errors.
    pub p: f64,
    /// Curvature values fed to the elastic alignment (the DP is quadratic in this).
    pub srvf_samples: usize,
    /// fdasrsf's `grid_dim` for the DP.
    pub srvf_grid_dim: usize,
    /// Floor of |κ0| in ε, relative to the RMS of κ0 (see [`Metrics::curvature_error`]).
    pub curvature_floor_rel: f64,
    /// Nozzle height for v*, m.
    pub height_m: Option<f64>,
    /// Printing time t_p, s.
    pub print_time_s: Option<f64>,
    /// Gravity for v*, m/s².
    pub gravity_m_s2: f64,
    /// Leave the target's bridge segments out of the reward and deviations.
    pub exclude_bridges: bool,
}

impl Default for MetricOptions {
    fn default() -> Self {
        MetricOptions {
            coherence_segment: 256,
            curvature_step_m: None,
            curvature_smoothing_steps: 2.0,
            p: 2.0,
            srvf_samples: 201,
            srvf_grid_dim: 7,
            curvature_floor_rel: 0.1,
            height_m: None,
            print_time_s: None,
            gravity_m_s2: 9.81,
            exclude_bridges: false,
        }
    }
}

/// Elastic (SRVF) comparison of the curvature functions.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Srvf {
    /// fdasrsf's amplitude distance Dy between κ_T and the aligned κ_P.
    pub amplitude_distance: f64,
    /// fdasrsf's phase distance Dx, radians.
    pub phase_distance: f64,
    /// Arc length of the samples below, m.
    pub arc_length_m: Vec<f64>,
    /// Warping function γ on [0, 1].
    pub warping: Vec<f64>,
    /// κ_T, 1/m.
    pub target_curvature_per_m: Vec<f64>,
    /// κ_P before alignment, 1/m.
    pub printed_curvature_per_m: Vec<f64>,
    /// κ_P ∘ γ, 1/m.
    pub aligned_curvature_per_m: Vec<f64>,
}

/// Every metric of a printed curve against its target. Reward and deviations are over the
/// common arc length min(S_T, S_P).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// −∫|x_T(S) − x_P(S)| dS over the common arc length, m².
    pub reward: f64,
    /// ∫|x_T − x_P| dS divided by the common length, m.
    pub mean_deviation_m: f64,
    /// Fréchet distance between the two polylines as given (continuous, within 0.01 %), m.
    pub frechet_m: f64,
    /// Hausdorff distance between the two polylines as given (every point of both, within
    /// 0.01 %), m.
    pub hausdorff_m: f64,
    /// sqrt(∫|x_T − x_P|² dS / common length), m.
    pub rms_deviation_m: f64,
    /// Coherence of κ_T and κ_P.
    pub coherence: Coherence,
    /// Elastic alignment of κ_T and κ_P.
    pub srvf: Srvf,
    /// The paper's ε = [∫ |1 − κ/κ0|^p dS]^{1/p} on the aligned curvatures (units m^{1/p}).
    /// κ0 ≈ 0 makes it undefined, so it is computed as [∫ (|κ0 − κ| / max(|κ0|, floor))^p dS]^{1/p}
    /// with floor = max(curvature_floor_rel · RMS(κ0), 1 / common length): equal to the paper's
    /// where |κ0| ≥ floor, finite everywhere, and 0 for a perfect print.
    pub curvature_error: f64,
    /// ‖κ − κ0‖_p / ‖κ0‖_p on the aligned curvatures (the denominator floored like ε's κ0).
    pub curvature_error_rel: f64,
    /// Printing time t_p, s (as given).
    pub print_time_s: Option<f64>,
    /// Printed arc length S_total, m.
    pub printed_length_m: f64,
    /// Target arc length, m.
    pub target_length_m: f64,
    /// min(target, printed) arc length, m.
    pub common_length_m: f64,
    /// (S_total / t_p) / sqrt(g h), when time and height are given.
    pub v_star: Option<f64>,
    /// Curvature sampling step used, m.
    pub curvature_step_m: f64,
    /// The shape score controllers are ranked by: mean deviation + Hausdorff +
    /// [`COMPOSITE_CURVATURE_WEIGHT_M`] × curvature error, m (lower is better; see
    /// [`composite_score_m`]). 0 in results written before it existed; +∞ (written `null`)
    /// for a print that could not be scored.
    #[serde(default, deserialize_with = "null_as_infinity")]
    pub composite_score_m: f64,
}

fn null_as_infinity<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// Metres of composite score per unit of curvature error ε: 10 mm, so that a print whose shape
/// is off by ε = 0.1 costs as much as one that is displaced by 1 mm.
pub const COMPOSITE_CURVATURE_WEIGHT_M: f64 = 0.010;

/// The composite shape score, m: mean deviation (registration along the arc) + Hausdorff
/// distance (a missing or extra loop anywhere) + 10 mm × curvature error ε (the shape of the
/// line itself). The paper's reward alone scores a tangle that waits near the target better
/// than a legible but displaced figure (design note on learning, §0); each term catches what
/// the others miss. A non-finite term makes the score +∞, so such a print never wins.
pub fn composite_score_m(mean_deviation_m: f64, hausdorff_m: f64, curvature_error: f64) -> f64 {
    let score = mean_deviation_m + hausdorff_m + COMPOSITE_CURVATURE_WEIGHT_M * curvature_error;
    if score.is_finite() {
        score
    } else {
        f64::INFINITY
    }
}

fn check_options(o: &MetricOptions) -> Result<(), PatternError> {
    let bad = |f: &str, r: &str| Err(PatternError::invalid(format!("metrics.{f}"), r));
    if o.coherence_segment < 2 {
        return bad("coherence_segment", "must be at least 2");
    }
    if let Some(h) = o.curvature_step_m
        && !(h > 0.0 && h.is_finite())
    {
        return bad("curvature_step_m", "must be positive and finite");
    }
    if !(o.p >= 1.0 && o.p.is_finite()) {
        return bad("p", "must be finite and >= 1");
    }
    if !(o.curvature_smoothing_steps >= 0.0 && o.curvature_smoothing_steps <= 100.0) {
        return bad("curvature_smoothing_steps", "must be in [0, 100]");
    }
    if !(3..=2000).contains(&o.srvf_samples) {
        return bad("srvf_samples", "must be in 3..=2000");
    }
    if !(1..=20).contains(&o.srvf_grid_dim) {
        return bad("srvf_grid_dim", "must be in 1..=20");
    }
    if !(o.curvature_floor_rel > 0.0 && o.curvature_floor_rel.is_finite()) {
        return bad("curvature_floor_rel", "must be positive and finite");
    }
    if let Some(h) = o.height_m
        && !(h > 0.0 && h.is_finite())
    {
        return bad("height_m", "must be positive and finite");
    }
    if let Some(t) = o.print_time_s
        && !(t > 0.0 && t.is_finite())
    {
        return bad("print_time_s", "must be positive and finite");
    }
    if !(o.gravity_m_s2 > 0.0 && o.gravity_m_s2.is_finite()) {
        return bad("gravity_m_s2", "must be positive and finite");
    }
    Ok(())
}

fn linear_resample(x: &[f64], m: usize) -> Vec<f64> {
    let n = x.len();
    (0..m)
        .map(|k| {
            let u = k as f64 * (n - 1) as f64 / (m - 1) as f64;
            let i = (u.floor() as usize).min(n - 2);
            let t = u - i as f64;
            x[i] * (1.0 - t) + x[i + 1] * t
        })
        .collect()
}

fn trapezoid(y: &[f64], h: f64) -> f64 {
    y.windows(2).map(|w| 0.5 * (w[0] + w[1]) * h).sum()
}

/// Every metric of `printed` against `target`.
pub fn evaluate(
    target: &Polyline,
    printed: &Polyline,
    opts: &MetricOptions,
) -> Result<Metrics, PatternError> {
    check_options(opts)?;
    let lt = target.length_m();
    let lp = printed.length_m();
    if lt <= 0.0 {
        return Err(PatternError::ZeroLength {
            field: "target".into(),
        });
    }
    if lp <= 0.0 {
        return Err(PatternError::ZeroLength {
            field: "printed".into(),
        });
    }
    let common = lt.min(lp);

    // Reward and deviations at equal arc length.
    let mut abs_int = 0.0;
    let mut sq_int = 0.0;
    let walked = walk_common(
        target,
        printed,
        0.0,
        common,
        opts.exclude_bridges,
        |a, b, h| {
            abs_int += segment_abs_integral(a, b, h);
            sq_int += segment_sq_integral(a, b, h);
        },
    );
    let walked = walked.max(f64::MIN_POSITIVE);

    // Curvature samples.
    // Default step: 1024 samples over the common length, but never finer than the coarser
    // curve's mean vertex spacing (a step below it sees the polyline's corners, not its shape).
    let mean_spacing = (lt / (target.len() - 1) as f64).max(lp / (printed.len() - 1) as f64);
    let step = opts
        .curvature_step_m
        .unwrap_or((common / 1023.0).max(mean_spacing).min(common / 63.0));
    let n = ((common / step + 1e-9).floor() as usize + 1).min(2_000_000);
    if n < 4 {
        return Err(PatternError::invalid(
            "metrics.curvature_step_m",
            format!("step {step} m leaves fewer than 4 samples on the common length {common} m"),
        ));
    }
    let kt = curvature_uniform(target, step, n, opts.curvature_smoothing_steps);
    let kp = curvature_uniform(printed, step, n, opts.curvature_smoothing_steps);

    // Distances between the curves as given, every point of every segment (full lengths).
    let hausdorff_m = distance::hausdorff_polyline(&target.points_m, &printed.points_m);
    let frechet_m = distance::frechet_polyline(&target.points_m, &printed.points_m, hausdorff_m);

    let coherence = coherence(&kt, &kp, 1.0 / step, opts.coherence_segment);

    // Elastic alignment on a coarser copy of κ.
    let m = opts.srvf_samples.min(n);
    let kt_s = linear_resample(&kt, m);
    let kp_s = linear_resample(&kp, m);
    let s_m: Vec<f64> = (0..m)
        .map(|k| (n - 1) as f64 * step * k as f64 / (m - 1) as f64)
        .collect();
    let al = pairwise_align(&kt_s, &kp_s, &s_m, opts.srvf_grid_dim);
    let ds = s_m[1] - s_m[0];

    let p = opts.p;
    let rms_k0 = (kt_s.iter().map(|k| k * k).sum::<f64>() / m as f64).sqrt();
    let floor = (opts.curvature_floor_rel * rms_k0).max(1.0 / common);
    // 1 − κ/κ0 = (κ0 − κ)/κ0, with |κ0| floored in the denominator only, so that a print
    // identical to its target scores 0 also where κ0 = 0.
    let ratio_term: Vec<f64> = kt_s
        .iter()
        .zip(&al.aligned)
        .map(|(&k0, &k)| ((k0 - k).abs() / k0.abs().max(floor)).powf(p))
        .collect();
    let curvature_error = trapezoid(&ratio_term, ds).powf(1.0 / p);
    let diff_p: Vec<f64> = kt_s
        .iter()
        .zip(&al.aligned)
        .map(|(&k0, &k)| (k - k0).abs().powf(p))
        .collect();
    let ref_p: Vec<f64> = kt_s.iter().map(|k0| k0.abs().powf(p)).collect();
    let num = trapezoid(&diff_p, ds).powf(1.0 / p);
    let den = trapezoid(&ref_p, ds)
        .powf(1.0 / p)
        .max(floor * (s_m[m - 1]).powf(1.0 / p));
    let curvature_error_rel = num / den;

    let v_star = match (opts.print_time_s, opts.height_m) {
        (Some(t), Some(h)) => Some((lp / t) / (opts.gravity_m_s2 * h).sqrt()),
        _ => None,
    };

    let mean_deviation_m = abs_int / walked;
    Ok(Metrics {
        composite_score_m: composite_score_m(mean_deviation_m, hausdorff_m, curvature_error),
        reward: -abs_int,
        mean_deviation_m,
        frechet_m,
        hausdorff_m,
        rms_deviation_m: (sq_int / walked).sqrt(),
        coherence,
        srvf: Srvf {
            amplitude_distance: al.amplitude_distance,
            phase_distance: al.phase_distance,
            arc_length_m: s_m,
            warping: al.gamma,
            target_curvature_per_m: kt_s,
            printed_curvature_per_m: kp_s,
            aligned_curvature_per_m: al.aligned,
        },
        curvature_error,
        curvature_error_rel,
        print_time_s: opts.print_time_s,
        printed_length_m: lp,
        target_length_m: lt,
        common_length_m: common,
        v_star,
        curvature_step_m: step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abs_integral_matches_fine_quadrature() {
        let cases = [
            ([1.0, 0.0], [-1.0, 0.5], 2.0),
            ([0.3, 0.3], [0.3, 0.3], 1.0),
            ([1.0, 1.0], [-1.0, -1.0], 1.0),
            ([0.0, 0.0], [2.0, 0.0], 0.5),
        ];
        for (a, b, h) in cases {
            let n = 200_000;
            let mut q = 0.0;
            for k in 0..n {
                let t = (k as f64 + 0.5) / n as f64;
                q += (a[0] + (b[0] - a[0]) * t).hypot(a[1] + (b[1] - a[1]) * t) * h / n as f64;
            }
            let e = segment_abs_integral(a, b, h);
            assert!((e - q).abs() < 1e-8, "{e} vs {q}");
        }
    }

    #[test]
    fn parallel_offset_line_deviation_is_offset_times_length() {
        let t = Polyline::new(vec![[0.0, 0.0], [0.1, 0.0]]).unwrap();
        let p = Polyline::new(vec![[0.0, 0.002], [0.05, 0.002], [0.12, 0.002]]).unwrap();
        let d = deviation_integral(&t, &p, 0.0, 0.1);
        assert!((d - 0.002 * 0.1).abs() < 1e-15);
        let d2 = deviation_integral(&t, &p, 0.02, 0.07);
        assert!((d2 - 0.002 * 0.05).abs() < 1e-15);
    }

    #[test]
    fn frechet_of_known_pair() {
        let a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        let b = [[0.0, 1.0], [2.0, 1.0]];
        // b's first point must pair with a's middle point or a's last with b's first.
        assert!((discrete_frechet(&a, &b) - 2f64.sqrt()).abs() < 1e-12);
        // The continuous distance pairs b's start with a's start and walks both evenly: 1.
        let continuous = distance::frechet_polyline(&a, &b, 0.0);
        assert!((continuous - 1.0).abs() < 1e-4, "{continuous}");
        assert!((distance::hausdorff_polyline(&a, &b) - 1.0).abs() < 1e-12);
    }
}
