//! The squashed Gaussian policy of V-RACER (Novati & Koumoutsakos 2019), in the pre-tanh space `u`.
//!
//! The learner stores `u` (never the bounded action), so the importance weight and the KL divergence
//! are those of plain diagonal Gaussians: the tanh Jacobian is the same for π and μ at the same `u`
//! and cancels in π/μ. The standard deviation is state independent, σ = f(x) = (x + √(1+x²))/2
//! (smarties' "cheap softplus"), initialised to `f⁻¹(initial_std)`.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// |u| is clipped here: tanh(8.3178) = 1 − float ε (smarties `Continuous_policy.h`).
pub const MAX_PRE_TANH: f64 = 8.317_766_135_032_86;
/// Exploration noise ξ is redrawn uniformly in [−3, 3] when |ξ| > 3 (smarties `NORMDIST_MAX`).
pub const NOISE_TRUNCATION: f64 = 3.0;

/// σ = (x + √(1+x²))/2: positive, smooth, ≈ x for large x and → 0⁺ as x → −∞.
pub fn std_from_param(x: f64) -> f64 {
    0.5 * (x + (1.0 + x * x).sqrt())
}

/// The inverse of [`std_from_param`]: x = (σ² − 1/4)/σ.
pub fn param_from_std(sigma: f64) -> f64 {
    (sigma * sigma - 0.25) / sigma
}

/// log N(u; m, s) of one dimension.
pub fn log_normal_density(u: f64, mean: f64, std: f64) -> f64 {
    let z = (u - mean) / std;
    -0.5 * z * z - std.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
}

/// log ρ = Σ_d log N(u_d; m_π,d, σ_π,d) − log N(u_d; m_μ,d, σ_μ,d), clamped to ±`clip`.
pub fn log_importance_weight(
    u: &[f64],
    pi_mean: &[f64],
    pi_std: &[f64],
    mu_mean: &[f64],
    mu_std: &[f64],
    clip: f64,
) -> f64 {
    let mut log_rho = 0.0;
    for d in 0..u.len() {
        log_rho += log_normal_density(u[d], pi_mean[d], pi_std[d])
            - log_normal_density(u[d], mu_mean[d], mu_std[d]);
    }
    log_rho.clamp(-clip, clip)
}

/// Which Kullback–Leibler divergence the ReF-ER penalty uses (rl.md §1.5, the sources disagree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KlDirection {
    /// KL(μ‖π): the paper's Rule 2 and Korali. The default.
    MuPi,
    /// KL(π‖μ): what smarties computes (`SMARTIES_OPPOSITE_KL`).
    PiMu,
}

/// Closed-form KL between diagonal Gaussians, KL(p‖q), summed over dimensions.
pub fn kl_gaussian(p_mean: &[f64], p_std: &[f64], q_mean: &[f64], q_std: &[f64]) -> f64 {
    let mut kl = 0.0;
    for d in 0..p_mean.len() {
        let dm = p_mean[d] - q_mean[d];
        kl += (q_std[d] / p_std[d]).ln()
            + (p_std[d] * p_std[d] + dm * dm) / (2.0 * q_std[d] * q_std[d])
            - 0.5;
    }
    kl
}

/// KL in the configured direction between the current policy π and the behaviour μ.
pub fn kl_divergence(
    direction: KlDirection,
    pi_mean: &[f64],
    pi_std: &[f64],
    mu_mean: &[f64],
    mu_std: &[f64],
) -> f64 {
    match direction {
        KlDirection::MuPi => kl_gaussian(mu_mean, mu_std, pi_mean, pi_std),
        KlDirection::PiMu => kl_gaussian(pi_mean, pi_std, mu_mean, mu_std),
    }
}

/// A standard normal draw, truncated as smarties does: |ξ| > 3 is redrawn uniformly in [−3, 3].
pub fn truncated_standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let xi: f64 = rng.sample(rand_distr::StandardNormal);
    if xi.abs() > NOISE_TRUNCATION {
        rng.random_range(-NOISE_TRUNCATION..=NOISE_TRUNCATION)
    } else {
        xi
    }
}

/// The affine map from tanh(u) ∈ (−1, 1) to the environment's bounds [lo, hi].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionMap {
    /// (hi + lo)/2 per dimension.
    pub shift: Vec<f64>,
    /// (hi − lo)/2 per dimension.
    pub scale: Vec<f64>,
}

impl ActionMap {
    /// From per-dimension bounds (lo, hi), lo < hi.
    pub fn from_bounds(bounds: &[(f64, f64)]) -> Self {
        ActionMap {
            shift: bounds.iter().map(|(lo, hi)| 0.5 * (hi + lo)).collect(),
            scale: bounds.iter().map(|(lo, hi)| 0.5 * (hi - lo)).collect(),
        }
    }

    /// a = shift + scale · tanh(u).
    pub fn to_env(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .zip(self.shift.iter().zip(&self.scale))
            .map(|(u, (shift, scale))| shift + scale * u.tanh())
            .collect()
    }

    /// log |da/du| summed over dimensions: log(scale · (1 − tanh²u)).
    pub fn log_jacobian(&self, u: &[f64]) -> f64 {
        u.iter()
            .zip(&self.scale)
            .map(|(u, scale)| (scale * (1.0 - u.tanh().powi(2))).ln())
            .sum()
    }
}

/// Sample u = m + σ ξ with truncated ξ, clipped to ±[`MAX_PRE_TANH`].
pub fn sample_pre_tanh<R: Rng + ?Sized>(rng: &mut R, mean: &[f64], std: &[f64]) -> Vec<f64> {
    mean.iter()
        .zip(std)
        .map(|(m, s)| (m + s * truncated_standard_normal(rng)).clamp(-MAX_PRE_TANH, MAX_PRE_TANH))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn std_mapping_inverts_and_is_positive() {
        for sigma in [1e-3, 0.1, 0.2f64.sqrt(), 1.0, 7.0] {
            let x = param_from_std(sigma);
            assert!((std_from_param(x) - sigma).abs() < 1e-12 * sigma.max(1.0));
        }
        assert!(std_from_param(-1e4) > 0.0);
    }

    #[test]
    fn rho_is_one_and_kl_zero_when_pi_equals_mu() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mean = [0.3, -1.2, 2.0];
        let std = [0.45, 0.1, 1.3];
        for _ in 0..100 {
            let u = sample_pre_tanh(&mut rng, &mean, &std);
            let log_rho = log_importance_weight(&u, &mean, &std, &mean, &std, 7.0);
            assert_eq!(log_rho, 0.0);
        }
        for dir in [KlDirection::MuPi, KlDirection::PiMu] {
            assert!(kl_divergence(dir, &mean, &std, &mean, &std).abs() < 1e-15);
        }
    }

    #[test]
    fn kl_directions_match_closed_forms() {
        // KL(N(0,1) || N(1,2)) = ln 2 + (1 + 1)/8 − 1/2
        let kl = kl_gaussian(&[0.0], &[1.0], &[1.0], &[2.0]);
        assert!((kl - (2f64.ln() + 0.25 - 0.5)).abs() < 1e-14);
        let mu_pi = kl_divergence(KlDirection::MuPi, &[1.0], &[2.0], &[0.0], &[1.0]);
        assert!((mu_pi - kl).abs() < 1e-14);
        let pi_mu = kl_divergence(KlDirection::PiMu, &[0.0], &[1.0], &[1.0], &[2.0]);
        assert!((pi_mu - kl).abs() < 1e-14);
    }

    #[test]
    fn tanh_jacobian_cancels_in_rho() {
        // ρ computed from the densities of the bounded action a = shift + scale tanh(u),
        // p_a(a) = p_u(u) / |da/du|, equals the pre-tanh ρ: the Jacobian is common to π and μ.
        let map = ActionMap::from_bounds(&[(-0.05, 0.05), (0.0, 0.02)]);
        let u = [0.7, -2.5];
        let (pi_m, pi_s) = ([0.5, -2.0], [0.3, 0.6]);
        let (mu_m, mu_s) = ([0.9, -2.4], [0.4, 0.5]);
        let log_jac = map.log_jacobian(&u);
        let log_pa = |m: &[f64], s: &[f64]| -> f64 {
            (0..2)
                .map(|d| log_normal_density(u[d], m[d], s[d]))
                .sum::<f64>()
                - log_jac
        };
        let rho_bounded = (log_pa(&pi_m, &pi_s) - log_pa(&mu_m, &mu_s)).exp();
        let rho_u = log_importance_weight(&u, &pi_m, &pi_s, &mu_m, &mu_s, 7.0).exp();
        assert!((rho_bounded - rho_u).abs() < 1e-12 * rho_u);
        assert!(log_jac.is_finite() && log_jac < 0.0);
    }

    #[test]
    fn log_rho_is_clamped() {
        let lr = log_importance_weight(&[5.0], &[5.0], &[0.01], &[0.0], &[0.01], 7.0);
        assert_eq!(lr, 7.0);
        let lr = log_importance_weight(&[0.0], &[5.0], &[0.01], &[0.0], &[0.01], 7.0);
        assert_eq!(lr, -7.0);
    }

    #[test]
    fn noise_is_truncated_and_actions_bounded() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20000 {
            assert!(truncated_standard_normal(&mut rng).abs() <= NOISE_TRUNCATION);
        }
        let map = ActionMap::from_bounds(&[(-0.01, 0.01)]);
        let a = map.to_env(&[MAX_PRE_TANH]);
        assert!(a[0] <= 0.01 && a[0] > 0.0099);
    }
}
