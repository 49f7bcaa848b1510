//! The V-RACER network (Novati & Koumoutsakos 2019): one trunk (an MLP, or an LSTM run over a
//! truncated window from a zero state) with a linear head emitting `[V, mean_1..mean_nA]`, and a
//! state-independent σ parameter mapped through (x + √(1+x²))/2.
//!
//! Parameters are plain tensors in a fixed order (not a `VarStore`, whose map has no order), so
//! that initialisation from our own seeded RNG, the hand-written Adam state and checkpoints all
//! line up by index.

use crate::policy::param_from_std;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// Trunk architecture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    /// Feed-forward layers (`hidden_sizes`, default 2×128).
    Mlp,
    /// One LSTM layer (`lstm_units`, default 128, the paper's network) over the last
    /// `bptt_window` observations plus the current one.
    Lstm,
}

/// Hidden activation of the MLP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// x/(1+|x|), the S-ICML (paper-era) choice.
    SoftSign,
    /// tanh, the S-HEAD choice.
    Tanh,
}

/// Shape of a network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetShape {
    /// Trunk kind.
    pub kind: NetworkKind,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// MLP hidden sizes.
    pub hidden_sizes: Vec<usize>,
    /// LSTM units.
    pub lstm_units: usize,
    /// MLP activation.
    pub activation: Activation,
}

/// Input of a forward pass.
pub enum NetInput {
    /// [B, obs_dim] normalised observations (MLP).
    Flat(Tensor),
    /// [B, W, obs_dim] windows, right aligned, and [B, W] masks (1 inside the window) (LSTM).
    Windows(Tensor, Tensor),
}

/// The network and its parameters.
pub struct PolicyNet {
    shape: NetShape,
    names: Vec<String>,
    params: Vec<Tensor>,
}

impl PolicyNet {
    /// Build and initialise from `seed` (fan-in uniform weights, zero biases, head weights × the
    /// output factor, σ = `initial_std`).
    pub fn new(shape: NetShape, initial_std: f64, output_weight_factor: f64, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut names = Vec::new();
        let mut params = Vec::new();
        let mut uniform = |rows: usize, cols: usize, bound: f64| -> Tensor {
            let data: Vec<f32> = (0..rows * cols)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect();
            Tensor::from_slice(&data).reshape([rows as i64, cols as i64])
        };
        let mut add = |name: String, t: Tensor| {
            names.push(name);
            params.push(t);
        };
        let mut width = shape.obs_dim;
        match shape.kind {
            NetworkKind::Mlp => {
                for (i, &h) in shape.hidden_sizes.iter().enumerate() {
                    add(
                        format!("mlp{i}.weight"),
                        uniform(h, width, 1.0 / (width as f64).sqrt()),
                    );
                    add(
                        format!("mlp{i}.bias"),
                        Tensor::zeros([h as i64], (Kind::Float, tch::Device::Cpu)),
                    );
                    width = h;
                }
            }
            NetworkKind::Lstm => {
                let h = shape.lstm_units;
                let bound = 1.0 / (h as f64).sqrt();
                add("lstm.w_ih".into(), uniform(4 * h, width, bound));
                add("lstm.w_hh".into(), uniform(4 * h, h, bound));
                // Gates in the order i, f, g, o: input and output start closed, forget open
                // (smarties LSTM_PRIME_FAC).
                let mut bias = vec![0f32; 4 * h];
                for k in 0..h {
                    bias[k] = -1.0;
                    bias[h + k] = 1.0;
                    bias[3 * h + k] = -1.0;
                }
                add("lstm.bias".into(), Tensor::from_slice(&bias));
                width = h;
            }
        }
        let out = 1 + shape.act_dim;
        add(
            "head.weight".into(),
            uniform(out, width, output_weight_factor / (width as f64).sqrt()),
        );
        add(
            "head.bias".into(),
            Tensor::zeros([out as i64], (Kind::Float, tch::Device::Cpu)),
        );
        let sigma0 = vec![param_from_std(initial_std) as f32; shape.act_dim];
        add("sigma_param".into(), Tensor::from_slice(&sigma0));
        let params = params
            .into_iter()
            .map(|p| p.set_requires_grad(true))
            .collect();
        PolicyNet {
            shape,
            names,
            params,
        }
    }

    /// The shape.
    pub fn shape(&self) -> &NetShape {
        &self.shape
    }

    /// Parameter names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Parameters, in order (they require grad).
    pub fn params(&self) -> &[Tensor] {
        &self.params
    }

    /// Set the mean rows of the output head (weights and bias) to exactly 0, so the untrained
    /// policy's mean is 0 for every input: a residual policy then starts as its base exactly
    /// (residual policy learning, Silver et al. 2018).
    pub fn zero_mean_head(&mut self) {
        let act_dim = self.shape.act_dim as i64;
        tch::no_grad(|| {
            for (name, p) in self.names.iter().zip(self.params.iter_mut()) {
                if name == "head.weight" || name == "head.bias" {
                    let _ = p.narrow(0, 1, act_dim).zero_();
                }
            }
        });
    }

    /// Multiply the mean rows of the output head (weights and bias) by `factor`: a policy's
    /// residual made smaller (a factor of 0 is [`zero_mean_head`](Self::zero_mean_head)).
    pub fn scale_mean_head(&mut self, factor: f64) {
        let act_dim = self.shape.act_dim as i64;
        tch::no_grad(|| {
            for (name, p) in self.names.iter().zip(self.params.iter_mut()) {
                if name == "head.weight" || name == "head.bias" {
                    let _ = p.narrow(0, 1, act_dim).g_mul_scalar_(factor);
                }
            }
        });
    }

    /// Set every action's σ to `std` (the mean is left as it is): a policy loaded from the
    /// pretrained writer then explores like a fresh one.
    pub fn set_std(&mut self, std: f64) {
        let param = param_from_std(std);
        tch::no_grad(|| {
            for (name, p) in self.names.iter().zip(self.params.iter_mut()) {
                if name == "sigma_param" {
                    let _ = p.fill_(param);
                }
            }
        });
    }

    /// Zero every gradient but the value row's of the output head (after a backward pass):
    /// the step that follows trains the critic's last layer alone and leaves the policy as it
    /// is (Adam moves nothing whose gradient and moments are zero).
    pub fn keep_value_row_gradient_only(&mut self) {
        tch::no_grad(|| {
            for (name, p) in self.names.iter().zip(self.params.iter()) {
                let mut g = p.grad();
                if !g.defined() {
                    continue;
                }
                if name == "head.weight" || name == "head.bias" {
                    let rows = g.size()[0];
                    let _ = g.narrow(0, 1, rows - 1).zero_();
                } else {
                    let _ = g.zero_();
                }
            }
        });
    }

    /// Deep copies of the parameters (for the kept best policy and checkpoints).
    pub fn snapshot(&self) -> Vec<Tensor> {
        self.params.iter().map(|p| p.detach().copy()).collect()
    }

    /// A copy that shares no storage with this network and tracks no gradient: an actor's frozen
    /// policy, which the learner's in-place updates cannot reach.
    pub fn detached_copy(&self) -> PolicyNet {
        PolicyNet {
            shape: self.shape.clone(),
            names: self.names.clone(),
            params: self.snapshot(),
        }
    }

    /// Overwrite the parameters with `values` (same order and shapes).
    pub fn load(&mut self, values: &[Tensor]) -> Result<(), tch::TchError> {
        tch::no_grad(|| {
            for (p, v) in self.params.iter().zip(values) {
                p.shallow_clone().f_copy_(v)?;
            }
            Ok(())
        })
    }

    /// σ = (x + √(1+x²))/2 of the state-independent parameter, [nA].
    pub fn sigma(&self) -> Tensor {
        let x = self.params.last().expect("sigma parameter");
        (x + (x * x + 1.0).sqrt()) * 0.5
    }

    fn activate(&self, x: Tensor) -> Tensor {
        match self.shape.activation {
            Activation::SoftSign => &x / (x.abs() + 1.0),
            Activation::Tanh => x.tanh(),
        }
    }

    /// Forward pass: (V [B], mean [B, nA]).
    pub fn forward(&self, input: &NetInput) -> (Tensor, Tensor) {
        let hidden = match (self.shape.kind, input) {
            (NetworkKind::Mlp, NetInput::Flat(x)) => {
                let mut h = x.shallow_clone();
                let layers = self.shape.hidden_sizes.len();
                for i in 0..layers {
                    h = self.activate(h.linear(&self.params[2 * i], Some(&self.params[2 * i + 1])));
                }
                h
            }
            (NetworkKind::Lstm, NetInput::Windows(x, mask)) => {
                let (w_ih, w_hh, bias) = (&self.params[0], &self.params[1], &self.params[2]);
                let batch = x.size()[0];
                let steps = x.size()[1];
                let units = self.shape.lstm_units as i64;
                let mut h = Tensor::zeros([batch, units], (Kind::Float, tch::Device::Cpu));
                let mut c = Tensor::zeros([batch, units], (Kind::Float, tch::Device::Cpu));
                for k in 0..steps {
                    // Select the input first: `x` needs no gradient, so no backward scatters
                    // into a full-window buffer for each step.
                    let gates =
                        x.select(1, k).linear(w_ih, Some(bias)) + h.linear::<Tensor>(w_hh, None);
                    let chunks = gates.chunk(4, 1);
                    let i = chunks[0].sigmoid();
                    let f = chunks[1].sigmoid();
                    let g = chunks[2].tanh();
                    let o = chunks[3].sigmoid();
                    let m = mask.select(1, k).unsqueeze(1);
                    // Steps before a sample's window keep it at the zero state.
                    c = (f * &c + i * g) * &m;
                    h = o * c.tanh() * &m;
                }
                h
            }
            _ => panic!("network input does not match the network kind"),
        };
        let n = self.params.len();
        let out = hidden.linear(&self.params[n - 3], Some(&self.params[n - 2]));
        let v = out.select(1, 0);
        let mean = out.narrow(1, 1, self.shape.act_dim as i64);
        (v, mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(kind: NetworkKind) -> NetShape {
        NetShape {
            kind,
            obs_dim: 3,
            act_dim: 2,
            hidden_sizes: vec![8, 8],
            lstm_units: 6,
            activation: Activation::SoftSign,
        }
    }

    fn values(t: &Tensor) -> Vec<f32> {
        let n = t.numel();
        let mut out = vec![0f32; n];
        t.detach().copy_data(&mut out, n);
        out
    }

    #[test]
    fn masked_window_equals_the_short_window_from_a_zero_state() {
        let net = PolicyNet::new(shape(NetworkKind::Lstm), 0.5, 1.0, 3);
        let obs: Vec<f32> = (0..9).map(|k| (k as f32 * 0.37).sin()).collect();
        // window of 5 steps whose first 2 are outside the episode (masked), garbage in them
        let mut padded = vec![9.0f32; 6];
        padded.extend_from_slice(&obs);
        let long = NetInput::Windows(
            Tensor::from_slice(&padded).reshape([1, 5, 3]),
            Tensor::from_slice(&[0f32, 0.0, 1.0, 1.0, 1.0]).reshape([1, 5]),
        );
        let short = NetInput::Windows(
            Tensor::from_slice(&obs).reshape([1, 3, 3]),
            Tensor::from_slice(&[1f32, 1.0, 1.0]).reshape([1, 3]),
        );
        let (v1, m1) = net.forward(&long);
        let (v2, m2) = net.forward(&short);
        assert_eq!(values(&v1), values(&v2));
        assert_eq!(values(&m1), values(&m2));
    }

    #[test]
    fn output_layout_is_value_then_means_and_sigma_starts_at_the_initial_std() {
        let net = PolicyNet::new(shape(NetworkKind::Mlp), 0.2f64.sqrt(), 0.1, 1);
        let x = Tensor::from_slice(&[0.1f32, -0.2, 0.3, 1.0, 2.0, 3.0]).reshape([2, 3]);
        let (v, mean) = net.forward(&NetInput::Flat(x.shallow_clone()));
        assert_eq!(v.size(), vec![2]);
        assert_eq!(mean.size(), vec![2, 2]);
        // the head's row 0 is V, rows 1.. the means
        let n = net.params().len();
        let hidden = {
            let h1 = x.linear(&net.params()[0], Some(&net.params()[1]));
            let h1 = &h1 / (h1.abs() + 1.0);
            let h2 = h1.linear(&net.params()[2], Some(&net.params()[3]));
            &h2 / (h2.abs() + 1.0)
        };
        let out = hidden.linear(&net.params()[n - 3], Some(&net.params()[n - 2]));
        assert_eq!(values(&out.select(1, 0)), values(&v));
        assert_eq!(values(&out.narrow(1, 1, 2)), values(&mean));
        for s in values(&net.sigma()) {
            assert!((f64::from(s) - 0.2f64.sqrt()).abs() < 1e-6);
        }
        // same seed, same network
        let again = PolicyNet::new(shape(NetworkKind::Mlp), 0.2f64.sqrt(), 0.1, 1);
        for (a, b) in net.params().iter().zip(again.params()) {
            assert_eq!(values(a), values(b));
        }
    }

    #[test]
    fn only_the_value_rows_gradient_is_kept() {
        let mut net = PolicyNet::new(shape(NetworkKind::Mlp), 0.3, 1.0, 1);
        let x = Tensor::from_slice(&[0.1f32, -0.2, 0.3]).reshape([1, 3]);
        let (v, mean) = net.forward(&NetInput::Flat(x));
        (v.sum(tch::Kind::Float) + mean.sum(tch::Kind::Float) + net.sigma().sum(tch::Kind::Float))
            .backward();
        net.keep_value_row_gradient_only();
        for (name, p) in net.names().iter().zip(net.params()) {
            let g = values(&p.grad());
            if name.starts_with("head.") {
                let per_row = g.len() / 3; // V and two means
                assert!(g[..per_row].iter().any(|x| *x != 0.0), "{name}: V row lost");
                assert!(
                    g[per_row..].iter().all(|x| *x == 0.0),
                    "{name}: mean rows kept"
                );
            } else {
                assert!(g.iter().all(|x| *x == 0.0), "{name} kept a gradient");
            }
        }
    }
}
