//! Measuring a coil from the deposited curve: circle fit (radius, centre, residual), angular
//! rate from the unwrapped angle against deposition time, and the laying speed U_c = ΩR.

use crate::DepositedPoint;

/// A steady coil measured from deposited points.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CoilMeasurement {
    /// Centre x of the fitted circle, m.
    pub centre_x_m: f64,
    /// Centre y of the fitted circle, m.
    pub centre_y_m: f64,
    /// Radius R of the fitted circle, m.
    pub radius_m: f64,
    /// RMS distance of the points from the circle divided by R.
    pub residual_rel: f64,
    /// Angular rate Ω (absolute value) in rad/s.
    pub omega_rad_s: f64,
    /// Coiling frequency Ω/2π in Hz.
    pub frequency_hz: f64,
    /// Laying speed U_c = Ω·R in m/s.
    pub laying_speed_m_s: f64,
    /// Mean deposited thread radius a1, m.
    pub thread_radius_m: f64,
    /// Number of points used.
    pub points: usize,
}

/// Fit a circle (algebraic Kåsa fit) to the points deposited at t ≥ `from_t_s` and measure the
/// angular rate by a least-squares line through the unwrapped angle against time. `None` with
/// fewer than 8 points.
pub fn measure_coil(points: &[DepositedPoint], from_t_s: f64) -> Option<CoilMeasurement> {
    let pts: Vec<&DepositedPoint> = points.iter().filter(|p| p.t_s >= from_t_s).collect();
    let n = pts.len();
    if n < 8 {
        return None;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.x_m).sum::<f64>() / n as f64,
        pts.iter().map(|p| p.y_m).sum::<f64>() / n as f64,
    );
    // Kåsa: minimise Σ (u² + v² − 2 a u − 2 b v − c)² in centred coordinates.
    let (mut suu, mut svv, mut suv, mut su, mut sv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut suz, mut svz, mut sz) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (u, v) = (p.x_m - mx, p.y_m - my);
        let z = u * u + v * v;
        suu += u * u;
        svv += v * v;
        suv += u * v;
        su += u;
        sv += v;
        suz += u * z;
        svz += v * z;
        sz += z;
    }
    let nf = n as f64;
    // Normal equations for [2a, 2b, c].
    let m = [[suu, suv, su], [suv, svv, sv], [su, sv, nf]];
    let r = [suz, svz, sz];
    let sol = solve3(m, r)?;
    let (a, b) = (sol[0] / 2.0, sol[1] / 2.0);
    let radius = (sol[2] + a * a + b * b).max(0.0).sqrt();
    if radius.is_nan() || radius <= 0.0 {
        return None;
    }
    let (cx, cy) = (mx + a, my + b);
    let resid = (pts
        .iter()
        .map(|p| ((p.x_m - cx).hypot(p.y_m - cy) - radius).powi(2))
        .sum::<f64>()
        / nf)
        .sqrt()
        / radius;
    // Unwrapped angle vs time.
    let mut angle = Vec::with_capacity(n);
    let mut prev = (pts[0].y_m - cy).atan2(pts[0].x_m - cx);
    let mut acc = prev;
    for p in &pts {
        let th = (p.y_m - cy).atan2(p.x_m - cx);
        let mut d = th - prev;
        while d > std::f64::consts::PI {
            d -= 2.0 * std::f64::consts::PI;
        }
        while d < -std::f64::consts::PI {
            d += 2.0 * std::f64::consts::PI;
        }
        acc += d;
        prev = th;
        angle.push(acc);
    }
    let tm = pts.iter().map(|p| p.t_s).sum::<f64>() / nf;
    let am = angle.iter().sum::<f64>() / nf;
    let (mut stt, mut sta) = (0.0, 0.0);
    for (p, th) in pts.iter().zip(&angle) {
        stt += (p.t_s - tm).powi(2);
        sta += (p.t_s - tm) * (th - am);
    }
    if stt.is_nan() || stt <= 0.0 {
        return None;
    }
    let omega = (sta / stt).abs();
    let a1 = pts.iter().map(|p| p.radius_m).sum::<f64>() / nf;
    Some(CoilMeasurement {
        centre_x_m: cx,
        centre_y_m: cy,
        radius_m: radius,
        residual_rel: resid,
        omega_rad_s: omega,
        frequency_hz: omega / (2.0 * std::f64::consts::PI),
        laying_speed_m_s: omega * radius,
        thread_radius_m: a1,
        points: n,
    })
}

fn solve3(m: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut mk = m;
        for row in 0..3 {
            mk[row][k] = r[row];
        }
        *o = det(mk) / d;
    }
    Some(out)
}

/// Sideways spread of a deposited trace about its least-squares line, m: the RMS distance
/// of the points from the line (a straight trace gives ≈ 0).
pub fn trace_spread_m(points: &[DepositedPoint], from_t_s: f64) -> Option<f64> {
    let pts: Vec<&DepositedPoint> = points.iter().filter(|p| p.t_s >= from_t_s).collect();
    let n = pts.len();
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.x_m).sum::<f64>() / nf,
        pts.iter().map(|p| p.y_m).sum::<f64>() / nf,
    );
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (u, v) = (p.x_m - mx, p.y_m - my);
        sxx += u * u;
        syy += v * v;
        sxy += u * v;
    }
    // Smallest eigenvalue of the covariance = mean squared distance from the best line.
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    // lmin = det / lmax avoids the cancellation of tr − sqrt(tr² − 4 det) for a thin cloud.
    let lmax = 0.5 * (tr + (tr * tr - 4.0 * det).max(0.0).sqrt());
    let lmin = if lmax > 0.0 { det / lmax } else { 0.0 };
    Some((lmin.max(0.0) / nf).sqrt())
}
