//! The curve distribution a target-conditioned (generalist) policy is trained and evaluated on:
//! seeded random targets of six families, each one a [`Polyline`] in metres that leaves its
//! start along +x.
//!
//! - `smooth`: a curvature spline. κ(s) is a natural cubic interpolation of random knot values
//!   every 8–16 mm of arc, clamped to |κ| ≤ 1/`min_radius_m`, and the heading is its integral, so
//!   the bound holds everywhere (a spline of points would only bound it on average).
//! - `arc`: a straight lead, one circular arc (radius 2–6 `min_radius_m`, 90–300°) and a lead out.
//! - `corners`: 2–4 straight segments joined by rounded turns of 30–120° at radius
//!   `min_radius_m`, turning either way.
//! - `spiral`: an Archimedean spiral, inner radius ≥ 2 `min_radius_m`, 1.5–3 turns.
//! - `line`: a straight line, 4–10 cm (a writer must do no harm where there is nothing to
//!   correct: its normal offset integrates its actions, so a bias would drift).
//! - `word`: a random lowercase word of 3–6 letters in the Hershey script font, 14–20 mm a letter
//!   (its joins and loops are sharper than the bound: words are the hard family).
//!
//! Curve `index` of a distribution `seed` is a pure function of both (its own ChaCha stream), so
//! a training set and a held-out set are two seeds, and adding curves never changes earlier ones.

use pattern::Polyline;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// A family of the distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CurveFamily {
    /// A curvature spline.
    Smooth,
    /// One circular arc between straight leads.
    Arc,
    /// Straight segments joined by rounded turns.
    Corners,
    /// An Archimedean spiral.
    Spiral,
    /// A random word in the Hershey script font.
    Word,
    /// A straight line.
    Line,
}

impl std::str::FromStr for CurveFamily {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CurveFamily::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown curve family `{s}` (one of {})",
                    CurveFamily::ALL.map(|f| f.name()).join(", ")
                )
            })
    }
}

impl CurveFamily {
    /// Every family, in the order [`sample_curve`] cycles through them.
    pub const ALL: [CurveFamily; 6] = [
        CurveFamily::Smooth,
        CurveFamily::Arc,
        CurveFamily::Corners,
        CurveFamily::Spiral,
        CurveFamily::Word,
        CurveFamily::Line,
    ];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            CurveFamily::Smooth => "smooth",
            CurveFamily::Arc => "arc",
            CurveFamily::Corners => "corners",
            CurveFamily::Spiral => "spiral",
            CurveFamily::Word => "word",
            CurveFamily::Line => "line",
        }
    }
}

/// One curve of the distribution.
#[derive(Debug, Clone)]
pub struct SampledCurve {
    /// Its family.
    pub family: CurveFamily,
    /// A short name for tables (`smooth-3`, `word-tilde` …).
    pub name: String,
    /// The curve, starting at the origin along +x.
    pub curve: Polyline,
}

/// Point spacing of the generated curves, m.
const SPACING_M: f64 = 2.5e-4;

/// Curve `index` of distribution `seed`, with turns no tighter than `min_radius_m` (except the
/// word family's). Families cycle with the index, so every six consecutive curves hold one of
/// each.
pub fn sample_curve(seed: u64, index: u64, min_radius_m: f64) -> SampledCurve {
    sample_curve_of(&CurveFamily::ALL, seed, index, min_radius_m)
}

/// [`sample_curve`] over `families` only (cycling through them in their order; empty: all).
pub fn sample_curve_of(
    families: &[CurveFamily],
    seed: u64,
    index: u64,
    min_radius_m: f64,
) -> SampledCurve {
    let families = if families.is_empty() {
        &CurveFamily::ALL[..]
    } else {
        families
    };
    let r = min_radius_m.max(1e-4);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6375_7276_6573);
    rng.set_stream(index);
    let family = families[(index % families.len() as u64) as usize];
    let (curve, label) = match family {
        CurveFamily::Smooth => (smooth(&mut rng, r), index.to_string()),
        CurveFamily::Arc => (arc(&mut rng, r), index.to_string()),
        CurveFamily::Corners => (corners(&mut rng, r), index.to_string()),
        CurveFamily::Spiral => (spiral(&mut rng, r), index.to_string()),
        CurveFamily::Line => {
            let length = rng.random_range(0.04..0.10);
            (integrate_heading(length, |_| 0.0), index.to_string())
        }
        CurveFamily::Word => {
            let (curve, text) = word(&mut rng);
            (curve, text)
        }
    };
    SampledCurve {
        family,
        name: format!("{}-{label}", family.name()),
        curve,
    }
}

/// Integrate a heading `theta(s)` from 0 to `length_m` into points from the origin.
fn integrate_heading(length_m: f64, kappa: impl Fn(f64) -> f64) -> Polyline {
    let n = (length_m / SPACING_M).ceil().max(2.0) as usize;
    let ds = length_m / n as f64;
    let mut points = Vec::with_capacity(n + 1);
    let (mut x, mut y, mut theta) = (0.0f64, 0.0f64, 0.0f64);
    points.push([x, y]);
    for i in 0..n {
        // midpoint rule: the heading halfway along the step
        let k = kappa((i as f64 + 0.5) * ds);
        let mid = theta + 0.5 * k * ds;
        x += ds * mid.cos();
        y += ds * mid.sin();
        theta += k * ds;
        points.push([x, y]);
    }
    Polyline::new(points).expect("a generated curve has distinct points")
}

/// Natural cubic spline through (xs, ys), evaluated at `x` (clamped to the knots' range).
fn natural_cubic(xs: &[f64], ys: &[f64], second: &[f64], x: f64) -> f64 {
    let n = xs.len();
    let x = x.clamp(xs[0], xs[n - 1]);
    let i = xs.partition_point(|k| *k <= x).clamp(1, n - 1) - 1;
    let h = xs[i + 1] - xs[i];
    let a = (xs[i + 1] - x) / h;
    let b = (x - xs[i]) / h;
    a * ys[i]
        + b * ys[i + 1]
        + ((a * a * a - a) * second[i] + (b * b * b - b) * second[i + 1]) * h * h / 6.0
}

/// Second derivatives of the natural cubic spline through (xs, ys) (tridiagonal solve).
fn natural_second_derivatives(xs: &[f64], ys: &[f64]) -> Vec<f64> {
    let n = xs.len();
    let mut second = vec![0.0; n];
    if n < 3 {
        return second;
    }
    let mut u = vec![0.0; n];
    for i in 1..n - 1 {
        let sig = (xs[i] - xs[i - 1]) / (xs[i + 1] - xs[i - 1]);
        let p = sig * second[i - 1] + 2.0;
        second[i] = (sig - 1.0) / p;
        let d =
            (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) - (ys[i] - ys[i - 1]) / (xs[i] - xs[i - 1]);
        u[i] = (6.0 * d / (xs[i + 1] - xs[i - 1]) - sig * u[i - 1]) / p;
    }
    for i in (0..n - 1).rev() {
        second[i] = second[i] * second[i + 1] + u[i];
    }
    second
}

fn smooth(rng: &mut ChaCha8Rng, r: f64) -> Polyline {
    let length = rng.random_range(0.06..0.11);
    let kmax = 1.0 / r;
    let mut xs = vec![0.0];
    let mut ys = vec![0.0];
    while *xs.last().expect("one knot") < length {
        let next = xs.last().expect("one knot") + rng.random_range(0.008..0.016);
        xs.push(next);
        // mostly gentle bends, now and then one near the bound
        let k = if rng.random_bool(0.3) {
            rng.random_range(0.6..1.0)
        } else {
            rng.random_range(0.0..0.5)
        } * kmax;
        ys.push(if rng.random_bool(0.5) { k } else { -k });
    }
    let second = natural_second_derivatives(&xs, &ys);
    integrate_heading(length, |s| {
        natural_cubic(&xs, &ys, &second, s).clamp(-kmax, kmax)
    })
}

fn arc(rng: &mut ChaCha8Rng, r: f64) -> Polyline {
    let radius = rng.random_range(2.0..6.0) * r;
    let sweep = rng.random_range(0.5 * PI..300f64.to_radians());
    let lead = rng.random_range(0.01..0.02);
    let out = rng.random_range(0.01..0.02);
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let arc_len = radius * sweep;
    integrate_heading(lead + arc_len + out, |s| {
        if s > lead && s < lead + arc_len {
            sign / radius
        } else {
            0.0
        }
    })
}

fn corners(rng: &mut ChaCha8Rng, r: f64) -> Polyline {
    let turns = rng.random_range(2..=4usize);
    // (start of the turn along the arc, its length, its curvature)
    let mut pieces = Vec::new();
    let mut s = rng.random_range(0.01..0.025);
    for _ in 0..turns {
        let angle = rng.random_range(30f64..120.0).to_radians();
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let len = angle * r;
        pieces.push((s, len, sign / r));
        s += len + rng.random_range(0.01..0.025);
    }
    integrate_heading(s, |x| {
        pieces
            .iter()
            .find(|(s0, len, _)| x > *s0 && x < s0 + len)
            .map_or(0.0, |(_, _, k)| *k)
    })
}

fn spiral(rng: &mut ChaCha8Rng, r: f64) -> Polyline {
    let inner = rng.random_range(2.0..3.0) * r;
    let turns = rng.random_range(1.5..3.0);
    let pitch = rng.random_range(2.0..3.0) * r; // radial growth per turn
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let n = 2000;
    let points: Vec<[f64; 2]> = (0..=n)
        .map(|i| {
            let phi = turns * TAU * i as f64 / n as f64;
            let rad = inner + pitch * phi / TAU;
            [rad * phi.cos(), sign * rad * phi.sin()]
        })
        .collect();
    let curve = Polyline::new(points).expect("a spiral has distinct points");
    crate::task::place_target(&curve, [0.0, 0.0]).resampled(SPACING_M)
}

const LETTERS: &[u8] = b"abcdeghlmnortuvw";

fn word(rng: &mut ChaCha8Rng) -> (Polyline, String) {
    let len = rng.random_range(3..=6usize);
    let text: String = (0..len)
        .map(|_| LETTERS[rng.random_range(0..LETTERS.len())] as char)
        .collect();
    let width = len as f64 * rng.random_range(0.014..0.020);
    let spec: pattern::TargetSpec = serde_json::from_value(serde_json::json!({
        "preset": "cursive", "text": text, "width_m": width
    }))
    .expect("a cursive spec");
    let target = pattern::load_target(&spec, &pattern::Normalisation::default())
        .expect("lowercase letters always write");
    (crate::task::place_target(&target.curve, [0.0, 0.0]), text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs_curvature(curve: &Polyline, over_m: f64) -> f64 {
        let total = curve.length_m();
        let mut worst = 0.0f64;
        let mut s = over_m;
        while s + over_m < total {
            let a = curve.tangent_at_m(s - over_m);
            let b = curve.tangent_at_m(s + over_m);
            let turn = (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1]);
            worst = worst.max(turn.abs() / (2.0 * over_m));
            s += 2.5e-4;
        }
        worst
    }

    #[test]
    fn the_same_seed_and_index_give_the_same_curve_and_seeds_differ() {
        for index in 0..10 {
            let a = sample_curve(7, index, 3e-3);
            let b = sample_curve(7, index, 3e-3);
            assert_eq!(a.curve.points_m, b.curve.points_m, "{}", a.name);
            let c = sample_curve(8, index, 3e-3);
            assert_ne!(a.curve.points_m, c.curve.points_m, "{}", a.name);
        }
    }

    #[test]
    fn families_cycle_and_every_curve_starts_at_the_origin_along_x() {
        for index in 0..15 {
            let c = sample_curve(1, index, 3e-3);
            assert_eq!(c.family, CurveFamily::ALL[index as usize % 6]);
            let p = c.curve.point_at_m(0.0);
            assert!(p[0].abs() < 1e-9 && p[1].abs() < 1e-9, "{}: {p:?}", c.name);
            let t = c.curve.tangent_at_m(0.0);
            assert!(t[0] > 0.99, "{} leaves along {t:?}", c.name);
            let len = c.curve.length_m();
            assert!((0.03..0.6).contains(&len), "{}: {len} m", c.name);
        }
    }

    #[test]
    fn every_family_but_words_keeps_its_turns_no_tighter_than_the_bound() {
        let r = 3e-3;
        for index in 0..40 {
            let c = sample_curve(3, index, r);
            if c.family == CurveFamily::Word {
                continue;
            }
            // measured over ±1 mm; 5 % for the polyline's own discretisation
            let k = max_abs_curvature(&c.curve, 1e-3);
            assert!(k <= 1.05 / r, "{}: |κ| {k:.1} 1/m > 1/{r}", c.name);
        }
    }

    #[test]
    fn the_cubic_spline_interpolates_its_knots() {
        let xs = [0.0, 1.0, 2.5, 3.0];
        let ys = [1.0, -2.0, 0.5, 4.0];
        let second = natural_second_derivatives(&xs, &ys);
        for (x, y) in xs.iter().zip(ys) {
            assert!((natural_cubic(&xs, &ys, &second, *x) - y).abs() < 1e-12);
        }
        assert!(second[0].abs() < 1e-12 && second[3].abs() < 1e-12);
    }
}
