//! Retrace targets of V-RACER (Novati & Koumoutsakos 2019): with the advantage head removed the Retrace
//! recursion is the V-trace one,
//! `Q_t = r_{t+1} + γ [V_{t+1} + c_{t+1} (Q_{t+1} − V_{t+1})]`, `c = λ min(1, ρ)`,
//! with `Q_T = V_T` for a truncated episode and `Q_T = 0` for a terminal one. V is the stored,
//! latest known estimate; the sweep is redone lazily from the last sampled step (§1.7).

/// Inputs of one episode for the recursion. Index t runs over states 0..=T.
pub struct RetraceInputs<'a> {
    /// `rewards[t]` is the (already scaled) reward received on arriving in s_t; `rewards[0]` unused.
    pub rewards: &'a [f64],
    /// Latest value estimates V(s_t), t = 0..=T (V_T = 0 for a terminal episode).
    pub values: &'a [f64],
    /// Importance weights ρ_t, t = 0..=T (ρ_T is unused).
    pub rho: &'a [f64],
    /// Whether s_T is terminal (V = 0) rather than a truncation (bootstrap from V_T).
    pub terminal: bool,
    /// Discount γ.
    pub gamma: f64,
    /// Retrace λ.
    pub lambda: f64,
}

/// Recompute `qret[t]` for t = `from` down to 0 (with `qret[T]` set first); `from` is clamped to
/// T − 1. `qret` has length T + 1 and keeps its values above `from`.
pub fn sweep(inputs: &RetraceInputs<'_>, qret: &mut [f64], from: usize) {
    let last = inputs.values.len() - 1;
    qret[last] = if inputs.terminal {
        0.0
    } else {
        inputs.values[last]
    };
    if last == 0 {
        return;
    }
    let from = from.min(last - 1);
    for t in (0..=from).rev() {
        let next = t + 1;
        let c = inputs.lambda * inputs.rho[next].min(1.0);
        let v = inputs.values[next];
        qret[t] = inputs.rewards[next] + inputs.gamma * (v + c * (qret[next] - v));
    }
}

/// The whole episode's targets.
pub fn targets(inputs: &RetraceInputs<'_>) -> Vec<f64> {
    let mut qret = vec![0.0; inputs.values.len()];
    sweep(inputs, &mut qret, usize::MAX);
    qret
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_truncated_case() {
        // T = 3, γ = 0.9, λ = 1. rewards r1..r3 = 1, 2, 3; V = [0.5, 1.0, 2.0, 4.0]; ρ1 = 0.5, ρ2 = 2.
        // Q3 = V3 = 4
        // Q2 = r3 + γ V3                              = 3 + 3.6            = 6.6
        // Q1 = r2 + γ (V2 + min(1,ρ2)(Q2 − V2))       = 2 + 0.9 (2 + 4.6)  = 7.94
        // Q0 = r1 + γ (V1 + min(1,ρ1)(Q1 − V1))       = 1 + 0.9 (1 + 0.5·6.94) = 5.023
        let rewards = [0.0, 1.0, 2.0, 3.0];
        let values = [0.5, 1.0, 2.0, 4.0];
        let rho = [1.0, 0.5, 2.0, 0.0];
        let q = targets(&RetraceInputs {
            rewards: &rewards,
            values: &values,
            rho: &rho,
            terminal: false,
            gamma: 0.9,
            lambda: 1.0,
        });
        let expected = [5.023, 7.94, 6.6, 4.0];
        for (a, b) in q.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
    }

    #[test]
    fn terminal_case_does_not_bootstrap_and_lambda_scales_traces() {
        // Terminal: Q2 = 0, Q1 = r2 = 5, Q0 = r1 + γ(V1 + λ·1·(Q1 − V1)) with λ = 0.5:
        // 1 + 0.5 (3 + 0.5·2) = 3.
        let rewards = [0.0, 1.0, 5.0];
        let values = [9.0, 3.0, 0.0];
        let rho = [1.0, 1.5, 0.0];
        let q = targets(&RetraceInputs {
            rewards: &rewards,
            values: &values,
            rho: &rho,
            terminal: true,
            gamma: 0.5,
            lambda: 0.5,
        });
        assert_eq!(q, vec![3.0, 5.0, 0.0]);
    }

    #[test]
    fn on_policy_with_exact_values_is_the_discounted_return() {
        // ρ = 1, λ = 1: Q_t is the discounted return, whatever V is.
        let rewards = [0.0, 1.0, 1.0, 1.0, 1.0];
        let values = [3.0, -2.0, 7.0, 0.1, 0.0];
        let rho = [1.0; 5];
        let q = targets(&RetraceInputs {
            rewards: &rewards,
            values: &values,
            rho: &rho,
            terminal: true,
            gamma: 0.5,
            lambda: 1.0,
        });
        assert!((q[0] - (1.0 + 0.5 + 0.25 + 0.125)).abs() < 1e-12);
    }

    #[test]
    fn partial_sweep_leaves_later_targets() {
        let rewards = [0.0, 1.0, 2.0, 3.0];
        let values = [0.5, 1.0, 2.0, 4.0];
        let rho = [1.0, 0.5, 2.0, 0.0];
        let inputs = RetraceInputs {
            rewards: &rewards,
            values: &values,
            rho: &rho,
            terminal: false,
            gamma: 0.9,
            lambda: 1.0,
        };
        let full = targets(&inputs);
        let mut q = vec![f64::NAN, f64::NAN, 123.0, f64::NAN];
        sweep(&inputs, &mut q, 1);
        assert_eq!(q[2], 123.0);
        assert_eq!(q[3], 4.0);
        assert!((q[1] - (2.0 + 0.9 * (2.0 + 1.0 * (123.0 - 2.0)))).abs() < 1e-12);
        assert!(full[1] != q[1]);
    }
}
