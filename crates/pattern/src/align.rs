//! A rigid fit of one curve onto another (rotation and translation, no scaling): how a traced
//! physical print is laid over the target and the simulated deposit before they are compared.
//! Both curves are resampled at the same fractions of their arc length and the least-squares
//! rotation of the centred point sets is the closed-form 2-D Kabsch angle; the trace is tried
//! in both directions (a tracing may start at either end) and the better fit is kept. It is
//! then refined by iterating closest points (ICP), because a hand tracing's wobble lengthens it
//! and shifts arc-length correspondences.

use serde::{Deserialize, Serialize};

use crate::{PatternError, Polyline};

/// Samples per curve for the fit.
const FIT_SAMPLES: usize = 400;
/// Most vertices of the reference the closest points are taken from (a longer one is
/// resampled to this many).
const REFERENCE_SAMPLES: usize = 4000;
/// Closest-point iterations after the arc-length fit.
const ICP_ITERATIONS: usize = 30;

/// A rigid transform that lays `trace` over `reference`: p' = R(rotation) (p or reversed) + t.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidFit {
    /// Rotation, rad (counter-clockwise).
    pub rotation_rad: f64,
    /// Translation applied after the rotation, m.
    pub translation_m: [f64; 2],
    /// Whether the trace was reversed (it was traced from the other end).
    pub reversed: bool,
    /// RMS distance from the trace's samples to the closest points of the reference after the
    /// fit, m.
    pub rms_m: f64,
}

impl RigidFit {
    /// Apply to a point (the reversal is about the order of points, not a point's place).
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.rotation_rad.sin_cos();
        [
            c * p[0] - s * p[1] + self.translation_m[0],
            s * p[0] + c * p[1] + self.translation_m[1],
        ]
    }

    /// The trace moved onto the reference (reversed first when the fit says so).
    pub fn apply_to(&self, trace: &Polyline) -> Result<Polyline, PatternError> {
        let line = if self.reversed {
            trace.reversed()
        } else {
            trace.clone()
        };
        let points = line.points_m.iter().map(|&p| self.apply(p)).collect();
        Polyline::with_bridges(points, line.bridge.clone())
    }
}

/// The rigid transform that best lays `trace` over `reference` in the least-squares sense over
/// corresponding arc-length fractions.
pub fn rigid_fit(trace: &Polyline, reference: &Polyline) -> Option<RigidFit> {
    let r = reference.resampled_count(FIT_SAMPLES)?.points_m;
    let forward = trace.resampled_count(FIT_SAMPLES)?.points_m;
    let mut backward = forward.clone();
    backward.reverse();
    let a = kabsch(&forward, &r).map(|(rot, t, rms)| (rot, t, rms, false));
    let b = kabsch(&backward, &r).map(|(rot, t, rms)| (rot, t, rms, true));
    let best = match (a, b) {
        (Some(a), Some(b)) => {
            if b.2 < a.2 {
                b
            } else {
                a
            }
        }
        (a, b) => a.or(b)?,
    };
    let (mut angle, mut t, mut rms, reversed) = best;
    let source = if reversed { &backward } else { &forward };
    // The reference as it is (its own vertices, no chord error), unless it is very long.
    let dense = if reference.points_m.len() <= REFERENCE_SAMPLES {
        reference.points_m.clone()
    } else {
        reference.resampled_count(REFERENCE_SAMPLES)?.points_m
    };
    for _ in 0..ICP_ITERATIONS {
        let (s, c) = angle.sin_cos();
        let closest: Vec<[f64; 2]> = source
            .iter()
            .map(|p| {
                let q = [c * p[0] - s * p[1] + t[0], s * p[0] + c * p[1] + t[1]];
                closest_on(&dense, q)
            })
            .collect();
        let Some((a2, t2, rms2)) = kabsch(source, &closest) else {
            break;
        };
        let converged = (a2 - angle).abs() < 1e-12;
        (angle, t, rms) = (a2, t2, rms2);
        if converged {
            break;
        }
    }
    Some(RigidFit {
        rotation_rad: angle,
        translation_m: t,
        reversed,
        rms_m: rms,
    })
}

/// The point of the polyline `line` closest to `q`.
fn closest_on(line: &[[f64; 2]], q: [f64; 2]) -> [f64; 2] {
    let mut best = line[0];
    let mut best_d2 = f64::INFINITY;
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let u = if len2 > 0.0 {
            (((q[0] - a[0]) * ab[0] + (q[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = [a[0] + u * ab[0], a[1] + u * ab[1]];
        let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
        if d2 < best_d2 {
            best_d2 = d2;
            best = p;
        }
    }
    best
}

/// Rotation angle, translation and RMS residual of the least-squares rigid map p -> q.
fn kabsch(p: &[[f64; 2]], q: &[[f64; 2]]) -> Option<(f64, [f64; 2], f64)> {
    let n = p.len().min(q.len());
    if n == 0 {
        return None;
    }
    let mean = |v: &[[f64; 2]]| {
        let (sx, sy) = v[..n]
            .iter()
            .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
        [sx / n as f64, sy / n as f64]
    };
    let (cp, cq) = (mean(p), mean(q));
    let (mut dot, mut cross) = (0.0, 0.0);
    for i in 0..n {
        let (a, b) = (
            [p[i][0] - cp[0], p[i][1] - cp[1]],
            [q[i][0] - cq[0], q[i][1] - cq[1]],
        );
        dot += a[0] * b[0] + a[1] * b[1];
        cross += a[0] * b[1] - a[1] * b[0];
    }
    let angle = cross.atan2(dot);
    let (s, c) = angle.sin_cos();
    let t = [
        cq[0] - (c * cp[0] - s * cp[1]),
        cq[1] - (s * cp[0] + c * cp[1]),
    ];
    let sq: f64 = (0..n)
        .map(|i| {
            let x = c * p[i][0] - s * p[i][1] + t[0] - q[i][0];
            let y = s * p[i][0] + c * p[i][1] + t[1] - q[i][1];
            x * x + y * y
        })
        .sum();
    let rms = (sq / n as f64).sqrt();
    rms.is_finite().then_some((angle, t, rms))
}
