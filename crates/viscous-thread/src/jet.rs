//! The steady thin-jet profile U(s) below the nozzle (physics.md §4.1), used as the initial
//! state: U'' = U'²/U + (U U' − g)/(3ν), U(0) = U0, U'(L) = 0 (no tension at the bottom), solved
//! by shooting on U'(0) with bisection.

/// Speed U(s) sampled on a uniform grid s = 0..length (s measured downward from the nozzle).
#[derive(Debug, Clone)]
pub(crate) struct JetProfile {
    ds: f64,
    speed: Vec<f64>,
}

const GRID: usize = 2000;

impl JetProfile {
    /// Solve the profile for extrusion speed `u0`, kinematic viscosity `nu`, gravity `g` and
    /// fall length `length`.
    /// `capillary` = πγ/(6μQ) · sqrt(Q/π) adds the surface-tension term πγ a U'/(6μQ) with
    /// a = sqrt(Q/(πU)) (0 without surface tension).
    pub(crate) fn solve(u0: f64, nu: f64, g: f64, length: f64, capillary: f64) -> Self {
        let ds = length / GRID as f64;
        // Returns U'(L) (large positive on blow-up, negative when U stalls).
        let shoot = |slope: f64, out: Option<&mut Vec<f64>>| -> f64 {
            let rhs = |u: f64, p: f64| -> (f64, f64) {
                (
                    p,
                    p * p / u + (u * p - g) / (3.0 * nu) + capillary * p / u.sqrt(),
                )
            };
            let (mut u, mut p) = (u0, slope);
            let mut out = out;
            if let Some(o) = out.as_deref_mut() {
                o.clear();
                o.push(u);
            }
            for _ in 0..GRID {
                let (k1u, k1p) = rhs(u, p);
                let (k2u, k2p) = rhs(u + 0.5 * ds * k1u, p + 0.5 * ds * k1p);
                let (k3u, k3p) = rhs(u + 0.5 * ds * k2u, p + 0.5 * ds * k2p);
                let (k4u, k4p) = rhs(u + ds * k3u, p + ds * k3p);
                u += ds / 6.0 * (k1u + 2.0 * k2u + 2.0 * k3u + k4u);
                p += ds / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
                if !u.is_finite() || !p.is_finite() || u > 1e3 * u0.max(1.0) {
                    return f64::INFINITY;
                }
                if u <= 0.05 * u0 {
                    return -1.0;
                }
                if let Some(o) = out.as_deref_mut() {
                    o.push(u);
                }
            }
            p
        };
        let mut lo = 0.0;
        let mut hi = (g / u0).max(1.0);
        let mut grow = 0;
        while shoot(hi, None) < 0.0 && grow < 60 {
            lo = hi;
            hi *= 2.0;
            grow += 1;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if shoot(mid, None) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut speed = Vec::with_capacity(GRID + 1);
        let end = shoot(lo, Some(&mut speed));
        // If the stalled branch ended early, pad with the last value.
        let last = *speed.last().unwrap_or(&u0);
        speed.resize(GRID + 1, if end.is_finite() { last } else { u0 });
        for v in &mut speed {
            if !v.is_finite() || *v <= 0.0 {
                *v = u0;
            }
        }
        Self { ds, speed }
    }

    /// U at distance s below the nozzle (clamped to the grid).
    pub(crate) fn speed_at(&self, s: f64) -> f64 {
        let x = (s / self.ds).clamp(0.0, GRID as f64);
        let i = (x.floor() as usize).min(GRID - 1);
        let f = x - i as f64;
        self.speed[i] * (1.0 - f) + self.speed[i + 1] * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_starts_at_u0_and_ends_tension_free() {
        // Ribe oil at 5 cm: physics.md §4.1 gives U_c ≈ 3.2 cm/s.
        let nu = 97.0 / 970.0;
        let u0 = 2.15e-9 / (std::f64::consts::PI * 0.34e-3f64.powi(2));
        let p = JetProfile::solve(u0, nu, 9.81, 0.05, 0.0);
        assert!((p.speed_at(0.0) - u0).abs() < 1e-12);
        let uc = p.speed_at(0.05);
        assert!((uc - 0.032).abs() < 0.004, "U_c = {uc}");
        let slope_end = (p.speed_at(0.05) - p.speed_at(0.05 - 1e-4)) / 1e-4;
        let slope_mid = (p.speed_at(0.025) - p.speed_at(0.025 - 1e-4)) / 1e-4;
        assert!(
            slope_end.abs() < 0.05 * slope_mid.abs(),
            "{slope_end} vs {slope_mid}"
        );
    }
}
