//! Adam on plain tensors. Hand-written because tch's `nn::Optimizer` keeps its moment estimates
//! inside libtorch with no way to read or restore them, and checkpoint/resume must reproduce
//! training bit for bit. Follows smarties' Adam (β = (0.9, 0.999), ε added to √v̂).
//!
//! The moments are kept as one flat vector over all parameters, so that one update costs a
//! dozen tensor operations instead of a dozen per parameter (libtorch's per-operation overhead
//! dominates for networks this small).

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
    /// First moments, flattened over all parameters in order.
    pub m: Tensor,
    /// Second moments, flattened like `m`.
    pub v: Tensor,
}

fn flat_grads(params: &[Tensor]) -> Tensor {
    let grads: Vec<Tensor> = params
        .iter()
        .map(|p| {
            let g = p.grad();
            if g.defined() {
                g.reshape([-1])
            } else {
                p.zeros_like().reshape([-1])
            }
        })
        .collect();
    Tensor::cat(&grads, 0)
}

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: &[Tensor], beta1: f64, beta2: f64, eps: f64) -> Self {
        let n: i64 = params.iter().map(|p| p.numel() as i64).sum();
        let zeros = || Tensor::zeros([n], (tch::Kind::Float, tch::Device::Cpu));
        Adam {
            beta1,
            beta2,
            eps,
            steps: 0,
            m: zeros(),
            v: zeros(),
        }
    }

    /// One update with learning rate `lr` from the gradients accumulated in `params`, then clear
    /// the gradients (a parameter without a gradient counts as a zero gradient).
    pub fn step(&mut self, params: &[Tensor], lr: f64) {
        self.steps += 1;
        let bias1 = 1.0 - self.beta1.powi(self.steps as i32);
        let bias2 = 1.0 - self.beta2.powi(self.steps as i32);
        tch::no_grad(|| {
            let grad = flat_grads(params);
            let _ = self.m.g_mul_scalar_(self.beta1);
            let _ = self.m.g_add_(&(&grad * (1.0 - self.beta1)));
            let _ = self.v.g_mul_scalar_(self.beta2);
            let _ = self.v.g_add_(&(grad.square() * (1.0 - self.beta2)));
            let update = (&self.m * (lr / bias1)) / ((&self.v / bias2).sqrt() + self.eps);
            let mut offset = 0i64;
            for p in params {
                let n = p.numel() as i64;
                let _ = p
                    .shallow_clone()
                    .g_sub_(&update.narrow(0, offset, n).view_as(p));
                offset += n;
                let mut g = p.grad();
                if g.defined() {
                    let _ = g.zero_();
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic() {
        let params = vec![
            Tensor::from_slice(&[3.0f32, -2.0]).set_requires_grad(true),
            Tensor::from_slice(&[1.0f32, 0.5, -0.5, 2.0])
                .reshape([2, 2])
                .set_requires_grad(true),
        ];
        let mut adam = Adam::new(&params, 0.9, 0.999, 1e-7);
        for _ in 0..2000 {
            let loss = (&params[0] * &params[0]).sum(tch::Kind::Float)
                + (&params[1] - 1.0).square().sum(tch::Kind::Float);
            loss.backward();
            adam.step(&params, 1e-2);
        }
        let mut out = [0f32; 2];
        params[0].copy_data(&mut out, 2);
        assert!(out[0].abs() < 1e-2 && out[1].abs() < 1e-2, "{out:?}");
        let mut out = [0f32; 4];
        params[1].copy_data(&mut out, 4);
        assert!(out.iter().all(|x| (x - 1.0).abs() < 1e-2), "{out:?}");
        assert_eq!(adam.steps, 2000);
    }

    #[test]
    fn first_step_moves_each_parameter_by_the_learning_rate() {
        // Adam's first step is lr · g/|g| (bias-corrected moments, ε negligible).
        let p = vec![Tensor::from_slice(&[1.0f32, -1.0]).set_requires_grad(true)];
        let mut adam = Adam::new(&p, 0.9, 0.999, 1e-12);
        (&p[0] * Tensor::from_slice(&[3.0f32, -0.5]))
            .sum(tch::Kind::Float)
            .backward();
        adam.step(&p, 0.1);
        let mut out = [0f32; 2];
        p[0].copy_data(&mut out, 2);
        assert!(
            (out[0] - 0.9).abs() < 1e-6 && (out[1] + 0.9).abs() < 1e-6,
            "{out:?}"
        );
    }
}
