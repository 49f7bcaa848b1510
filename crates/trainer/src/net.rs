//! The V-RACER network (design/rl.md §1.2, §1.10): one trunk (an MLP, or an LSTM run over a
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

    /// Deep copies of the parameters (for the kept best policy and checkpoints).
    pub fn snapshot(&self) -> Vec<Tensor> {
        self.params.iter().map(|p| p.detach().copy()).collect()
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
                // Input projections for all steps at once.
                let projected = x.linear(w_ih, Some(bias));
                for k in 0..steps {
                    let gates = projected.select(1, k) + h.linear::<Tensor>(w_hh, None);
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
