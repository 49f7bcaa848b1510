//! Signed curvature κ(S) of a polyline at a uniform arc-length step.
//!
//! The curve is resampled at step h (points at S = 0, h, 2h, …); at each interior sample the
//! turning angle between the chords before and after it, divided by the mean of the two chord
//! lengths, estimates κ (positive when turning counter-clockwise). The estimate is then
//! smoothed with a Gaussian moving average of σ = `smoothing_steps`·h, truncated at 3σ, the
//! weights renormalised near the ends; the end samples copy their neighbour. Smoothing over a
//! couple of steps removes the chord-length noise of a dense, jittery deposit without blurring
//! features longer than a few h.

use crate::Polyline;

/// κ at S = 0, h, …, (n−1)h for `n` samples (`n ≥ 3` for a meaningful result), per metre.
pub fn curvature_uniform(line: &Polyline, step_m: f64, n: usize, smoothing_steps: f64) -> Vec<f64> {
    if n < 3 || !(step_m > 0.0) {
        return vec![0.0; n];
    }
    let pts: Vec<[f64; 2]> = (0..n).map(|k| line.point_at_m(k as f64 * step_m)).collect();
    let mut kappa = vec![0.0; n];
    for k in 1..n - 1 {
        let a = [pts[k][0] - pts[k - 1][0], pts[k][1] - pts[k - 1][1]];
        let b = [pts[k + 1][0] - pts[k][0], pts[k + 1][1] - pts[k][1]];
        let la = a[0].hypot(a[1]);
        let lb = b[0].hypot(b[1]);
        if la == 0.0 || lb == 0.0 {
            continue;
        }
        let cross = a[0] * b[1] - a[1] * b[0];
        let dot = a[0] * b[0] + a[1] * b[1];
        kappa[k] = cross.atan2(dot) / (0.5 * (la + lb));
    }
    kappa[0] = kappa[1];
    kappa[n - 1] = kappa[n - 2];
    gaussian_smooth(&kappa, smoothing_steps)
}

/// Gaussian moving average with σ in samples (σ ≤ 0: unchanged).
pub fn gaussian_smooth(x: &[f64], sigma: f64) -> Vec<f64> {
    if !(sigma > 0.0) || x.len() < 2 {
        return x.to_vec();
    }
    let half = (3.0 * sigma).ceil() as isize;
    let w: Vec<f64> = (-half..=half)
        .map(|j| (-0.5 * (j as f64 / sigma).powi(2)).exp())
        .collect();
    let n = x.len() as isize;
    (0..n)
        .map(|i| {
            let (mut s, mut ws) = (0.0, 0.0);
            for (k, wk) in w.iter().enumerate() {
                let j = i + k as isize - half;
                if (0..n).contains(&j) {
                    s += wk * x[j as usize];
                    ws += wk;
                }
            }
            s / ws
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_has_constant_curvature_one_over_r() {
        let r = 0.02;
        let pts: Vec<[f64; 2]> = (0..=2000)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 2000.0;
                [r * t.cos(), r * t.sin()]
            })
            .collect();
        let c = Polyline::new(pts).unwrap();
        let h = c.length_m() / 500.0;
        let k = curvature_uniform(&c, h, 500, 2.0);
        for v in &k {
            assert!((v - 1.0 / r).abs() / (1.0 / r) < 2e-3, "{v}");
        }
        // clockwise is negative
        let k2 = curvature_uniform(&c.reversed(), h, 500, 2.0);
        assert!(k2.iter().all(|v| *v < 0.0));
    }
}
