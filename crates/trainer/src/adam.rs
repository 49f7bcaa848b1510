//! Adam on plain tensors. Hand-written because tch's `nn::Optimizer` keeps its moment estimates
//! inside libtorch with no way to read or restore them, and checkpoint/resume must reproduce
//! training bit for bit. Follows smarties' Adam (β = (0.9, 0.999), ε added to √v̂).

use tch::Tensor;

/// Adam state for a list of parameters.
pub struct Adam {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to √v̂.
    pub eps: f64,
    /// Steps taken.
    pub steps: u64,
    /// First moments, one per parameter.
    pub m: Vec<Tensor>,
    /// Second moments, one per parameter.
    pub v: Vec<Tensor>,
}

impl Adam {
    /// Zero moments shaped like `params`.
    pub fn new(params: &[Tensor], beta1: f64, beta2: f64, eps: f64) -> Self {
        Adam {
            beta1,
            beta2,
            eps,
            steps: 0,
            m: params.iter().map(|p| p.zeros_like()).collect(),
            v: params.iter().map(|p| p.zeros_like()).collect(),
        }
    }

    /// One update with learning rate `lr` from the gradients accumulated in `params`, then clear
    /// the gradients. Parameters without a gradient are left alone.
    pub fn step(&mut self, params: &[Tensor], lr: f64) {
        self.steps += 1;
        let bias1 = 1.0 - self.beta1.powi(self.steps as i32);
        let bias2 = 1.0 - self.beta2.powi(self.steps as i32);
        tch::no_grad(|| {
            for ((p, m), v) in params.iter().zip(&mut self.m).zip(&mut self.v) {
                let mut grad = p.grad();
                if !grad.defined() {
                    continue;
                }
                *m = &*m * self.beta1 + &grad * (1.0 - self.beta1);
                *v = &*v * self.beta2 + (&grad * &grad) * (1.0 - self.beta2);
                let update = (&*m / bias1) / ((&*v / bias2).sqrt() + self.eps) * lr;
                let _ = p.shallow_clone().g_sub_(&update);
                let _ = grad.zero_();
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic() {
        let p = Tensor::from_slice(&[3.0f32, -2.0]).set_requires_grad(true);
        let params = vec![p];
        let mut adam = Adam::new(&params, 0.9, 0.999, 1e-7);
        for _ in 0..2000 {
            let loss = (&params[0] * &params[0]).sum(tch::Kind::Float);
            loss.backward();
            adam.step(&params, 1e-2);
        }
        let mut out = [0f32; 2];
        params[0].copy_data(&mut out, 2);
        assert!(out[0].abs() < 1e-2 && out[1].abs() < 1e-2, "{out:?}");
        assert_eq!(adam.steps, 2000);
    }
}
