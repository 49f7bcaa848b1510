//! Elastic alignment of two functions under the Fisher–Rao metric via their square-root slope
//! functions (SRSF, q = f' / sqrt(|f'| + eps)), following `fdasrsf` 2.7
//! (`pairwise_align_functions`, `elastic_distance`, default method "DP2", lam = 0):
//!
//! - f' from the interpolating cubic spline with not-a-knot ends (scipy `CubicSpline`);
//! - both SRSFs scaled to unit Euclidean norm for the search only;
//! - dynamic programming over the sample grid with the neighbourhood of coprime steps
//!   (i, j), 1 ≤ i, j ≤ grid_dim, edge cost ∫ (q1 − sqrt(slope)·q2)² dt on the piecewise
//!   constant SRSFs (fdasrsf's `dp_edge_weight`);
//! - the path interpolated onto the grid and rescaled to γ(0) = 0, γ(1) = 1;
//! - amplitude distance Dy = sqrt(∫ (q2∘γ·sqrt(γ') − q1)² dt), phase distance
//!   Dx = arccos(∫ sqrt(γ') dt) with numpy's `gradient` for γ'.
//!
//! Written from the published algorithm (Srivastava et al. 2011; Tucker's DP grid); no Rust
//! crate does elastic function alignment. The DP is O(M² · neighbourhood), so callers sample
//! functions to a few hundred points.

use serde::{Deserialize, Serialize};

/// The result of aligning f2 to f1.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Alignment {
    /// Warping function γ on the normalised grid (γ(0) = 0, γ(1) = 1).
    pub gamma: Vec<f64>,
    /// f2 ∘ γ on the original time grid.
    pub aligned: Vec<f64>,
    /// Amplitude distance Dy.
    pub amplitude_distance: f64,
    /// Phase distance Dx, radians.
    pub phase_distance: f64,
}

/// First derivative at the knots of scipy's `CubicSpline(time, f)` (not-a-knot ends).
pub fn spline_derivative(time: &[f64], f: &[f64]) -> Vec<f64> {
    let n = time.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let dx: Vec<f64> = time.windows(2).map(|w| w[1] - w[0]).collect();
    let slope: Vec<f64> = (0..n - 1).map(|i| (f[i + 1] - f[i]) / dx[i]).collect();
    if n == 2 {
        return vec![slope[0]; 2];
    }
    if n == 3 {
        // not-a-knot with three points: the interpolating parabola
        let a = (slope[1] - slope[0]) / (time[2] - time[0]);
        return vec![
            slope[0] - a * dx[0],
            slope[0] + a * dx[0],
            slope[1] + a * dx[1],
        ];
    }
    // Tridiagonal system for the knot slopes s (lower l, diagonal d, upper u, right side b).
    let mut l = vec![0.0; n];
    let mut d = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut b = vec![0.0; n];
    d[0] = dx[1];
    u[0] = time[2] - time[0];
    let w = time[2] - time[0];
    b[0] = ((dx[0] + 2.0 * w) * dx[1] * slope[0] + dx[0] * dx[0] * slope[1]) / w;
    for i in 1..n - 1 {
        l[i] = dx[i];
        d[i] = 2.0 * (dx[i - 1] + dx[i]);
        u[i] = dx[i - 1];
        b[i] = 3.0 * (dx[i] * slope[i - 1] + dx[i - 1] * slope[i]);
    }
    let w = time[n - 1] - time[n - 3];
    l[n - 1] = w;
    d[n - 1] = dx[n - 3];
    b[n - 1] = (dx[n - 2] * dx[n - 2] * slope[n - 3]
        + (2.0 * w + dx[n - 2]) * dx[n - 3] * slope[n - 2])
        / w;
    // Thomas algorithm (the system is diagonally dominant in its interior rows).
    for i in 1..n {
        let m = l[i] / d[i - 1];
        d[i] -= m * u[i - 1];
        b[i] -= m * b[i - 1];
    }
    let mut s = vec![0.0; n];
    s[n - 1] = b[n - 1] / d[n - 1];
    for i in (0..n - 1).rev() {
        s[i] = (b[i] - u[i] * s[i + 1]) / d[i];
    }
    s
}

/// fdasrsf's `f_to_srsf`: q = f' / sqrt(|f'| + eps).
pub fn srsf(f: &[f64], time: &[f64]) -> Vec<f64> {
    spline_derivative(time, f)
        .into_iter()
        .map(|g| g / (g.abs() + f64::EPSILON).sqrt())
        .collect()
}

/// numpy's `gradient(y, h)` with the default first-order ends.
fn gradient(y: &[f64], h: f64) -> Vec<f64> {
    let n = y.len();
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| {
            if i == 0 {
                (y[1] - y[0]) / h
            } else if i == n - 1 {
                (y[n - 1] - y[n - 2]) / h
            } else {
                (y[i + 1] - y[i - 1]) / (2.0 * h)
            }
        })
        .collect()
}

/// numpy's `interp(x, xp, fp)` for increasing `xp` (clamped outside).
fn interp(x: f64, xp: &[f64], fp: &[f64]) -> f64 {
    let n = xp.len();
    if x <= xp[0] {
        return fp[0];
    }
    if x >= xp[n - 1] {
        return fp[n - 1];
    }
    let j = xp.partition_point(|&v| v <= x).clamp(1, n - 1);
    let (x0, x1) = (xp[j - 1], xp[j]);
    if x1 == x0 {
        return fp[j];
    }
    fp[j - 1] + (fp[j] - fp[j - 1]) * (x - x0) / (x1 - x0)
}

fn trapezoid(y: &[f64], x: &[f64]) -> f64 {
    y.windows(2)
        .zip(x.windows(2))
        .map(|(y, x)| 0.5 * (y[0] + y[1]) * (x[1] - x[0]))
        .sum()
}

fn coprime_steps(grid_dim: usize) -> Vec<(usize, usize)> {
    fn gcd(mut a: usize, mut b: usize) -> usize {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    }
    let mut v = Vec::new();
    for i in 1..=grid_dim {
        for j in 1..=grid_dim {
            if gcd(i, j) == 1 {
                v.push((i, j));
            }
        }
    }
    v
}

/// Cost of the straight edge from (a, c) to (b, d) in (t1, t2), with q1, q2 piecewise
/// constant on the grid `t` (index hints `ai`, `ci` = the sample intervals holding a and c).
#[allow(clippy::too_many_arguments)]
fn edge_weight(
    q1: &[f64],
    q2: &[f64],
    t: &[f64],
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    ai: usize,
    ci: usize,
) -> f64 {
    let n = t.len();
    let slope = (d - c) / (b - a);
    let rslope = slope.sqrt();
    let (mut t1, mut t2) = (a, c);
    let (mut i1, mut i2) = (ai, ci);
    let mut res = 0.0;
    while t1 < b && t2 < d {
        if i1 > n - 2 || i2 > n - 2 {
            break;
        }
        let cand1 = t[i1 + 1];
        let cand2 = a + (t[i2 + 1] - c) / slope;
        let (mut n1, mut n2, ni1, ni2);
        if (cand1 - cand2).abs() < 1e-6 {
            n1 = t[i1 + 1];
            n2 = t[i2 + 1];
            ni1 = i1 + 1;
            ni2 = i2 + 1;
        } else if cand1 < cand2 {
            n1 = cand1;
            n2 = c + slope * (n1 - a);
            ni1 = i1 + 1;
            ni2 = i2;
        } else {
            n1 = cand2;
            n2 = t[i2 + 1];
            ni1 = i1;
            ni2 = i2 + 1;
        }
        if n1 > b {
            n1 = b;
        }
        if n2 > d {
            n2 = d;
        }
        let dq = q1[i1] - rslope * q2[i2];
        res += (n1 - t1) * dq * dq;
        t1 = n1;
        t2 = n2;
        i1 = ni1;
        i2 = ni2;
    }
    res
}

/// The warping γ (on [0, 1], sampled like `time`) that best aligns SRSF `q2` to `q1`, by
/// fdasrsf's DP2 with lam = 0.
pub fn optimum_reparam(q1: &[f64], time: &[f64], q2: &[f64], grid_dim: usize) -> Vec<f64> {
    let m = time.len();
    if m < 2 {
        return vec![0.0; m];
    }
    let norm = |q: &[f64]| q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let scale = |q: &[f64]| {
        let nq = norm(q);
        if nq > 0.0 {
            q.iter().map(|v| v / nq).collect::<Vec<_>>()
        } else {
            q.to_vec()
        }
    };
    let q1 = scale(q1);
    let q2 = scale(q2);
    // index of the interval holding each grid point (dp_all_indexes on identical grids)
    let idx: Vec<usize> = (0..m).map(|i| i.min(m - 2)).collect();
    let nbhd = coprime_steps(grid_dim.max(1));
    // E[r*m + c]: best cost to (t1 = time[c], t2 = time[r]); P: predecessor.
    let mut e = vec![f64::INFINITY; m * m];
    let mut p = vec![0usize; m * m];
    e[0] = 0.0;
    for tr in 1..m {
        for tc in 1..m {
            let mut best = f64::INFINITY;
            let mut arg = 0usize;
            for &(dr, dc) in &nbhd {
                if dr > tr || dc > tc {
                    continue;
                }
                let (sr, sc) = (tr - dr, tc - dc);
                let prev = e[m * sr + sc];
                if !prev.is_finite() {
                    continue;
                }
                let w = edge_weight(
                    &q1, &q2, time, time[sc], time[tc], time[sr], time[tr], idx[sc], idx[sr],
                );
                let cand = prev + w;
                if cand < best {
                    best = cand;
                    arg = m * sr + sc;
                }
            }
            e[m * tr + tc] = best;
            p[m * tr + tc] = arg;
        }
    }
    // Walk back from (1, 1).
    let mut g = vec![time[m - 1]];
    let mut tt = vec![time[m - 1]];
    let (mut tr, mut tc) = (m - 1, m - 1);
    while tr > 0 && tc > 0 {
        let q = p[tr * m + tc];
        tr = q / m;
        tc = q % m;
        g.push(time[tr]);
        tt.push(time[tc]);
    }
    g.reverse();
    tt.reverse();
    let gam0: Vec<f64> = time.iter().map(|&t| interp(t, &tt, &g)).collect();
    let (g0, g1) = (gam0[0], gam0[m - 1]);
    gam0.iter().map(|v| (v - g0) / (g1 - g0)).collect()
}

/// Align `f2` to `f1` (both sampled on `time`) and measure the elastic distances, as
/// `fdasrsf.pairwise_align_functions` and `fdasrsf.utility_functions.elastic_distance` do.
pub fn pairwise_align(f1: &[f64], f2: &[f64], time: &[f64], grid_dim: usize) -> Alignment {
    let m = time.len().min(f1.len()).min(f2.len());
    if m < 2 {
        return Alignment::default();
    }
    let (f1, f2, time) = (&f1[..m], &f2[..m], &time[..m]);
    let q1 = srsf(f1, time);
    let q2 = srsf(f2, time);
    let gamma = optimum_reparam(&q1, time, &q2, grid_dim);
    let span = time[m - 1] - time[0];
    let warped_t: Vec<f64> = gamma.iter().map(|g| span * g + time[0]).collect();
    let aligned: Vec<f64> = warped_t.iter().map(|&t| interp(t, time, f2)).collect();
    // warp_q_gamma
    let gam_dev = gradient(&gamma, 1.0 / (m - 1) as f64);
    let qw: Vec<f64> = warped_t
        .iter()
        .zip(&gam_dev)
        .map(|(&t, &gd)| interp(t, time, &q2) * gd.max(0.0).sqrt())
        .collect();
    let diff2: Vec<f64> = qw.iter().zip(&q1).map(|(a, b)| (a - b) * (a - b)).collect();
    let amplitude_distance = trapezoid(&diff2, time).sqrt();
    let time1: Vec<f64> = (0..m).map(|k| k as f64 / (m - 1) as f64).collect();
    let psi: Vec<f64> = gam_dev.iter().map(|g| g.max(0.0).sqrt()).collect();
    let dot = trapezoid(&psi, &time1).clamp(-1.0, 1.0);
    Alignment {
        gamma,
        aligned,
        amplitude_distance,
        phase_distance: dot.acos(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spline_derivative_is_exact_for_cubics() {
        let t: Vec<f64> = (0..9).map(|k| (k as f64 * 0.3).powf(1.2)).collect();
        let f: Vec<f64> = t.iter().map(|x| x * x * x - 2.0 * x + 1.0).collect();
        for (s, x) in spline_derivative(&t, &f).iter().zip(&t) {
            assert!(
                (s - (3.0 * x * x - 2.0)).abs() < 1e-9,
                "{s} vs {}",
                3.0 * x * x - 2.0
            );
        }
    }

    #[test]
    fn identical_functions_align_with_identity() {
        let t: Vec<f64> = (0..51).map(|k| k as f64 / 50.0).collect();
        let f: Vec<f64> = t.iter().map(|x| (6.0 * x).sin()).collect();
        let a = pairwise_align(&f, &f, &t, 7);
        assert!(a.amplitude_distance < 1e-9);
        assert!(a.phase_distance < 1e-6);
        for (g, x) in a.gamma.iter().zip(&t) {
            assert!((g - x).abs() < 1e-12);
        }
    }
}
