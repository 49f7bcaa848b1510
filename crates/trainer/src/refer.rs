//! ReF-ER schedules (Novati & Koumoutsakos 2019): the importance-weight cut-off c_max and the learning
//! rate annealed as 1/(1 + A t), the far-policy test, and the β update toward the far fraction D.

/// c_max(t) = 1 + C/(1 + A t), t in gradient steps (smarties: C = 4 means c_max starts at 5).
pub fn c_max(clip_imp_weight: f64, anneal: f64, grad_steps: u64) -> f64 {
    1.0 + clip_imp_weight / (1.0 + anneal * grad_steps as f64)
}

/// η(t) = η/(1 + A t).
pub fn learning_rate(base: f64, anneal: f64, grad_steps: u64) -> f64 {
    base / (1.0 + anneal * grad_steps as f64)
}

/// A sample is far from the current policy when ρ > c_max or ρ < 1/c_max. ReF-ER is off (never
/// far) when c_max ≤ 1 (C ≤ 0).
pub fn is_far_policy(rho: f64, c_max: f64) -> bool {
    c_max > 1.0 && (rho > c_max || rho < 1.0 / c_max)
}

/// The β rate smarties uses when none is configured: 0.1·B / max(N_max, N_stored) (S-HEAD
/// `MemoryProcessing.cpp::updateCounters`).
pub fn default_beta_rate(batch_size: usize, buffer_max_steps: usize, stored_steps: usize) -> f64 {
    0.1 * batch_size as f64 / buffer_max_steps.max(stored_steps).max(1) as f64
}

/// One β update (S-HEAD form): if the far fraction exceeds D, β shrinks toward 0, else it grows
/// toward 1, each by at most `rate`; β stays in [0, 1].
pub fn update_beta(beta: f64, far_fraction: f64, target_fraction: f64, rate: f64) -> f64 {
    let shrink = rate.min(beta);
    if far_fraction > target_fraction {
        (1.0 - shrink) * beta
    } else {
        (1.0 - shrink) * beta + rate.min(1.0 - beta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_max_and_learning_rate_anneal() {
        assert_eq!(c_max(4.0, 5e-7, 0), 5.0);
        assert!((c_max(4.0, 5e-7, 2_000_000) - 3.0).abs() < 1e-12);
        assert!((learning_rate(1e-4, 5e-7, 2_000_000) - 5e-5).abs() < 1e-18);
    }

    #[test]
    fn far_policy_mask_at_the_boundaries() {
        let c = 5.0;
        assert!(!is_far_policy(5.0, c), "ρ = c_max is near");
        assert!(!is_far_policy(0.2, c), "ρ = 1/c_max is near");
        assert!(is_far_policy(5.0 + 1e-9, c));
        assert!(is_far_policy(0.2 - 1e-9, c));
        assert!(!is_far_policy(1.0, c));
        // ReF-ER off: nothing is far
        assert!(!is_far_policy(1e6, 1.0));
        assert!(!is_far_policy(1e-6, 1.0));
    }

    #[test]
    fn beta_moves_the_right_way() {
        let rate = 1e-2;
        // too many far-policy samples: β decreases
        let b = update_beta(0.5, 0.2, 0.1, rate);
        assert!((0.0..0.5).contains(&b));
        // few far-policy samples: β increases
        let b = update_beta(0.5, 0.05, 0.1, rate);
        assert!(b > 0.5 && b <= 1.0);
        // stays in [0, 1] at the ends
        assert!(update_beta(1.0, 0.0, 0.1, 0.5) <= 1.0);
        assert!(update_beta(0.0, 1.0, 0.1, 0.5) >= 0.0);
        // from 0, repeated near-policy updates approach 1
        let mut b = 0.0;
        for _ in 0..2000 {
            b = update_beta(b, 0.0, 0.1, rate);
        }
        assert!(b > 0.99);
    }
}
