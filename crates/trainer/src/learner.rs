//! The V-RACER learner with ReF-ER (Novati & Koumoutsakos 2019): acting with the squashed Gaussian,
//! storing episodes, one gradient step on a uniform minibatch with the ReF-ER loss, the metadata
//! write-back, the lazy Retrace sweep, the β update, FIFO eviction and the periodic refresh.
//! Synchronous and single-threaded in its own logic, so one seed gives one result. [`Actor`] is
//! its acting half on its own: a frozen copy of the policy that records one episode on a
//! collector thread while the learner runs its gradient steps ([`crate::env`]).

use crate::TrainError;
use crate::adam::Adam;
use crate::buffer::{Episode, ReplayBuffer};
use crate::config::{ValueLossWeighting, VracerConfig};
use crate::net::{NetInput, NetShape, NetworkKind, PolicyNet};
use crate::norm::Normaliser;
use crate::policy::{self, ActionMap, KlDirection, MAX_PRE_TANH};
use crate::refer;
use crate::retrace::{self, RetraceInputs};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::{Kind, Tensor};

pub use printing::{EpisodeEnd, RngState};

/// One action decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Act {
    /// Pre-tanh action u (what is stored).
    pub u: Vec<f64>,
    /// The environment action shift + scale·tanh(u).
    pub action: Vec<f64>,
    /// Policy mean (pre-tanh, clamped).
    pub mean: Vec<f64>,
    /// Policy std.
    pub std: Vec<f64>,
    /// V(s) at acting time (network units).
    pub value: f64,
}

/// Statistics of the last gradient step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// Fraction of the minibatch that was far-policy.
    pub batch_far_fraction: f64,
    /// Mean KL over the minibatch.
    pub mean_kl: f64,
    /// The loss value.
    pub loss: f64,
}

/// Everything of the learner except tensors, for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LearnerState {
    cfg: VracerConfig,
    shape: NetShape,
    action_map: ActionMap,
    buffer: ReplayBuffer,
    norm: Normaliser,
    beta: f64,
    grad_steps: u64,
    env_steps: u64,
    learning_started_at: Option<u64>,
    rng: RngState,
    adam_steps: u64,
    current: Option<Episode>,
    last_stats: StepStats,
    /// The collector's sampling stream (checkpoints from before collectors: a fresh one).
    #[serde(default)]
    actor_rng: Option<RngState>,
    /// Whether the normalisation was adopted with the weights (checkpoints from before: no).
    #[serde(default)]
    adopted_normaliser: bool,
}

/// The learner.
pub struct Vracer {
    cfg: VracerConfig,
    net: PolicyNet,
    adam: Adam,
    action_map: ActionMap,
    buffer: ReplayBuffer,
    norm: Normaliser,
    beta: f64,
    grad_steps: u64,
    env_steps: u64,
    learning_started_at: Option<u64>,
    rng: ChaCha8Rng,
    /// Sampling stream of the [`Actor`]s (stream 2), separate from `rng` (minibatches and the
    /// in-thread actions) so a collector's actions do not depend on how many minibatches ran
    /// beside it.
    actor_rng: ChaCha8Rng,
    current: Option<Episode>,
    last_stats: StepStats,
    /// The normalisation came with the weights ([`Vracer::adopt_normaliser`]): the start of
    /// learning keeps it instead of replacing it with the first buffer's statistics.
    adopted_normaliser: bool,
}

/// The sampling stream of the collector's actions for a learner seeded `seed`.
fn actor_stream(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(2);
    rng
}

impl Vracer {
    /// A fresh learner for observations of `obs_dim` and actions bounded by `bounds` (lo < hi).
    pub fn new(
        cfg: VracerConfig,
        kind: NetworkKind,
        obs_dim: usize,
        bounds: &[(f64, f64)],
        seed: u64,
    ) -> Result<Self, TrainError> {
        cfg.validate()?;
        if obs_dim == 0 {
            return Err(TrainError::config(
                "env.observation",
                "observation dimension is 0",
            ));
        }
        if bounds.is_empty() {
            return Err(TrainError::config("env.dof", "no action dimension"));
        }
        for (lo, hi) in bounds {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(TrainError::config(
                    "env.bounds",
                    format!("need lo < hi, got [{lo}, {hi}]"),
                ));
            }
        }
        let shape = NetShape {
            kind,
            obs_dim,
            act_dim: bounds.len(),
            hidden_sizes: cfg.hidden_sizes.clone(),
            lstm_units: cfg.lstm_units,
            activation: cfg.activation,
        };
        // Separate streams: network initialisation and sampling/exploration.
        let mut net = PolicyNet::new(
            shape,
            cfg.initial_std,
            cfg.output_weight_factor,
            seed ^ 0x6e65_7477,
        );
        if cfg.zero_mean_head {
            net.zero_mean_head();
        }
        let adam = Adam::new(net.params(), cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        Ok(Vracer {
            beta: cfg.initial_beta,
            cfg,
            net,
            adam,
            action_map: ActionMap::from_bounds(bounds),
            buffer: ReplayBuffer::new(),
            norm: Normaliser::identity(obs_dim),
            grad_steps: 0,
            env_steps: 0,
            learning_started_at: None,
            rng,
            actor_rng: actor_stream(seed),
            current: None,
            last_stats: StepStats::default(),
            adopted_normaliser: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &VracerConfig {
        &self.cfg
    }

    /// The replay memory.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// The network.
    pub fn net(&self) -> &PolicyNet {
        &self.net
    }

    /// Mutable network (to load a kept policy).
    pub fn net_mut(&mut self) -> &mut PolicyNet {
        &mut self.net
    }

    /// The state normalisation the policy acts through (refreshed while training, so a kept
    /// policy is its parameters together with this).
    pub fn normaliser(&self) -> &Normaliser {
        &self.norm
    }

    /// Replace the state normalisation (to act as a kept policy did).
    pub fn set_normaliser(&mut self, norm: Normaliser) {
        self.norm = norm;
    }

    /// Take the normalisation that came with weights trained elsewhere (the hindsight
    /// regression's) and keep it when learning starts: the weights were fitted under it, and
    /// replacing it with the first buffer's statistics would move every input of the network
    /// at once, and the policy with it, before a single gradient step. The reward scale is
    /// still set from that first buffer, and the periodic slow refresh still applies. (Jobs
    /// fine-tuning the shipped writer do not use it: measured worse, BENCHMARKS.md.)
    pub fn adopt_normaliser(&mut self, norm: Normaliser) {
        self.norm = norm;
        self.adopted_normaliser = true;
    }

    /// Hold the policy (shared layers, means, σ) through the value burn-in from now on
    /// ([`VracerConfig::critic_first`]).
    pub fn hold_policy_through_burn_in(&mut self) {
        self.cfg.critic_first = true;
    }

    /// Current β.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Gradient steps taken.
    pub fn grad_steps(&self) -> u64 {
        self.grad_steps
    }

    /// Environment steps recorded.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Statistics of the last gradient step.
    pub fn last_stats(&self) -> StepStats {
        self.last_stats
    }

    /// Mean σ of the policy.
    pub fn mean_sigma(&self) -> f64 {
        let s = self.net.sigma();
        s.mean(Kind::Float).double_value(&[])
    }

    /// The action map.
    pub fn action_map(&self) -> &ActionMap {
        &self.action_map
    }

    /// c_max now.
    pub fn c_max(&self) -> f64 {
        refer::c_max(
            self.cfg.clip_imp_weight,
            self.cfg.anneal_rate,
            self.grad_steps,
        )
    }

    fn obs_dim(&self) -> usize {
        self.net.shape().obs_dim
    }

    fn act_dim(&self) -> usize {
        self.net.shape().act_dim
    }

    fn input_view(&self) -> InputView<'_> {
        InputView {
            net: &self.net,
            norm: &self.norm,
            bptt_window: self.cfg.bptt_window,
        }
    }

    fn push_input(&self, history: &[f64], t: usize, flat: &mut Vec<f32>, mask: &mut Vec<f32>) {
        self.input_view().push_input(history, t, flat, mask);
    }

    fn make_input(&self, flat: Vec<f32>, mask: Vec<f32>, batch: usize) -> NetInput {
        self.input_view().make_input(flat, mask, batch)
    }

    /// (V, mean, std) of the policy at the last state of `history` (flattened states).
    pub fn evaluate_policy(&self, history: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
        self.input_view().evaluate(history)
    }

    /// How many of the last observations the network reads: 1 for the MLP, the BPTT window
    /// and the current one for the LSTM.
    pub fn input_frames(&self) -> usize {
        match self.net.shape().kind {
            NetworkKind::Mlp => 1,
            NetworkKind::Lstm => self.cfg.bptt_window + 1,
        }
    }

    /// Deterministic action (the mean through tanh) for evaluation.
    pub fn act_deterministic(&self, history: &[f64]) -> Vec<f64> {
        let (_, mean, _) = self.evaluate_policy(history);
        self.action_map.to_env(&mean)
    }

    /// Start recording an episode at observation `obs`.
    pub fn begin_episode(&mut self, obs: &[f64]) -> Result<(), TrainError> {
        self.current = Some(new_episode(self.obs_dim(), self.act_dim(), obs)?);
        Ok(())
    }

    /// A stochastic action for the current state of the episode being recorded.
    pub fn act(&mut self) -> Act {
        let history = &self.current.as_ref().expect("begin_episode first").states;
        let evaluated = self.evaluate_policy(history);
        sample_act(&mut self.rng, &self.action_map, evaluated)
    }

    /// Record the transition taken with `act`, then run the gradient steps now due.
    pub fn record(
        &mut self,
        act: &Act,
        reward: f64,
        next_obs: &[f64],
        end: Option<EpisodeEnd>,
    ) -> Result<(), TrainError> {
        push_transition(
            self.current.as_mut().expect("begin_episode first"),
            act,
            reward,
            next_obs,
        )?;
        self.env_steps += 1;
        if let Some(end) = end {
            self.finish_episode(end);
        }
        self.train_due()
    }

    fn finish_episode(&mut self, end: EpisodeEnd) {
        let mut ep = self.current.take().expect("an episode in progress");
        let terminal = end == EpisodeEnd::Terminal;
        let last_value = if terminal {
            0.0
        } else {
            self.evaluate_policy(&ep.states).0
        };
        ep.terminal = terminal;
        ep.values.push(last_value);
        self.store_episode(ep);
    }

    /// Store a finished episode (its values complete, V_T included): fresh metadata, its Q^ret,
    /// and the start of learning once the memory holds `buffer_min_steps`.
    fn store_episode(&mut self, mut ep: Episode) {
        let len = ep.len();
        ep.rho = vec![1.0; len + 1];
        ep.rho[len] = 0.0;
        ep.far = vec![false; len];
        ep.kl = vec![0.0; len];
        ep.qret = vec![0.0; len + 1];
        if len == 0 {
            return; // nothing to learn from (an episode needs s_0 and s_T)
        }
        self.recompute_qret(&mut ep);
        self.buffer.push(ep);
        if self.learning_started_at.is_none()
            && self.buffer.stored_steps() >= self.cfg.buffer_min_steps
        {
            if self.adopted_normaliser {
                // the reward scale is this task's own (the values are learned here)
                let mut fresh = self.norm.clone();
                fresh.update_from(&self.buffer, 1.0);
                self.norm.reward_scale = fresh.reward_scale;
            } else {
                self.norm.update_from(&self.buffer, 1.0);
            }
            for i in 0..self.buffer.episodes().len() {
                self.sweep_episode(i, usize::MAX);
            }
            self.learning_started_at = Some(self.env_steps);
        }
    }

    /// A frozen copy of the current policy (parameters and state normalisation) with the
    /// collector's sampling stream, to act one episode on another thread. Give it back with
    /// [`Vracer::store_actor_episode`].
    pub fn actor(&mut self) -> Actor {
        self.frozen_copy()
    }

    /// A frozen copy of the current policy for deterministic acting on another thread
    /// ([`Actor::act_deterministic`]: the same actions as [`Vracer::act_deterministic`]); its
    /// sampling stream is a copy and is never given back.
    pub fn frozen_copy(&self) -> Actor {
        Actor {
            net: self.net.detached_copy(),
            norm: self.norm.clone(),
            action_map: self.action_map.clone(),
            bptt_window: self.cfg.bptt_window,
            rng: self.actor_rng.clone(),
            current: None,
            finished: None,
        }
    }

    /// Store the episode `actor` recorded and take its sampling stream back (the gradient steps
    /// it makes due run at the next [`Vracer::train_due`]).
    pub fn store_actor_episode(&mut self, actor: Actor) -> Result<(), TrainError> {
        let Actor { rng, finished, .. } = actor;
        let ep = finished.ok_or_else(|| {
            TrainError::config("learner", "the collector returned no finished episode")
        })?;
        if ep.obs_dim != self.obs_dim() || ep.act_dim != self.act_dim() {
            return Err(TrainError::config(
                "env.observation",
                "the collector's episode does not fit the network",
            ));
        }
        self.actor_rng = rng;
        self.env_steps += ep.len() as u64;
        self.store_episode(ep);
        Ok(())
    }

    fn recompute_qret(&self, ep: &mut Episode) {
        let scaled: Vec<f64> = ep
            .rewards
            .iter()
            .map(|r| r * self.norm.reward_scale)
            .collect();
        let q = retrace::targets(&RetraceInputs {
            rewards: &scaled,
            values: &ep.values,
            rho: &ep.rho,
            terminal: ep.terminal,
            gamma: self.cfg.gamma,
            lambda: self.cfg.retrace_lambda,
        });
        ep.qret = q;
    }

    fn sweep_episode(&mut self, index: usize, from: usize) {
        let scale = self.norm.reward_scale;
        let (gamma, lambda) = (self.cfg.gamma, self.cfg.retrace_lambda);
        let ep = self.buffer.episode_mut(index);
        let scaled: Vec<f64> = ep.rewards.iter().map(|r| r * scale).collect();
        let mut q = std::mem::take(&mut ep.qret);
        retrace::sweep(
            &RetraceInputs {
                rewards: &scaled,
                values: &ep.values,
                rho: &ep.rho,
                terminal: ep.terminal,
                gamma,
                lambda,
            },
            &mut q,
            from,
        );
        ep.qret = q;
    }

    /// Run the gradient steps due: `grad_steps_per_env_step` per environment step since the buffer
    /// first held `buffer_min_steps`.
    pub fn train_due(&mut self) -> Result<(), TrainError> {
        let Some(start) = self.learning_started_at else {
            return Ok(());
        };
        let due =
            ((self.env_steps - start) as f64 * self.cfg.grad_steps_per_env_step).floor() as u64 + 1;
        while self.grad_steps < due {
            self.train_step()?;
        }
        Ok(())
    }

    /// Forward pass of a minibatch: the loss ingredients of rl.md §1.5.
    fn batch_forward(&self, batch: &[(usize, usize)]) -> BatchForward {
        let cfg = &self.cfg;
        let (nb, na) = (batch.len(), self.act_dim());
        let (mut flat, mut mask) = (Vec::new(), Vec::new());
        let mut u = Vec::with_capacity(nb * na);
        let mut mu_m = Vec::with_capacity(nb * na);
        let mut mu_s = Vec::with_capacity(nb * na);
        let mut qret = Vec::with_capacity(nb);
        for &(e, t) in batch {
            let ep = &self.buffer.episodes()[e];
            self.push_input(&ep.states, t, &mut flat, &mut mask);
            u.extend(ep.action(t).iter().map(|x| *x as f32));
            mu_m.extend(ep.mean(t).iter().map(|x| *x as f32));
            mu_s.extend(ep.std(t).iter().map(|x| *x as f32));
            qret.push(ep.qret[t] as f32);
        }
        let input = self.make_input(flat, mask, nb);
        let shape2 = [nb as i64, na as i64];
        let u = Tensor::from_slice(&u).reshape(shape2);
        let mu_m = Tensor::from_slice(&mu_m).reshape(shape2);
        let mu_s = Tensor::from_slice(&mu_s).reshape(shape2);
        let qret = Tensor::from_slice(&qret);

        let (v, mean) = self.net.forward(&input);
        // The mean is clamped to ±8.3178 as smarties stores it. Beyond the bound the clamp zeroes
        // the mean's gradient in both directions (smarties zeroes only the outward part); the
        // trunk still moves through the other samples, and the bound is 18σ₀ from 0.
        let mean = mean.clamp(-MAX_PRE_TANH, MAX_PRE_TANH);
        let sigma = self.net.sigma().unsqueeze(0).expand_as(&mean);
        // log densities without the common constant (it cancels in ρ and in the gradient)
        let logp = |m: &Tensor, s: &Tensor| -> Tensor {
            let z = (&u - m) / s;
            (z.square() * -0.5 - s.log()).sum_dim_intlist(1, false, Kind::Float)
        };
        let logp_pi = logp(&mean, &sigma);
        let logp_mu = logp(&mu_m, &mu_s);
        let log_rho = (&logp_pi - &logp_mu)
            .detach()
            .clamp(-cfg.log_rho_clip, cfg.log_rho_clip);
        let rho = log_rho.exp();
        let kl_closed = |pm: &Tensor, ps: &Tensor, qm: &Tensor, qs: &Tensor| -> Tensor {
            ((qs / ps).log() + (ps.square() + (pm - qm).square()) / (qs.square() * 2.0) - 0.5)
                .sum_dim_intlist(1, false, Kind::Float)
        };
        let kl = match cfg.kl_direction {
            KlDirection::MuPi => kl_closed(&mu_m, &mu_s, &mean, &sigma),
            KlDirection::PiMu => kl_closed(&mean, &sigma, &mu_m, &mu_s),
        };
        BatchForward {
            v,
            qret,
            logp_pi,
            rho,
            kl,
        }
    }

    /// ρ and KL of stored transitions under the current policy (diagnostics and tests).
    pub fn importance_weights(&self, batch: &[(usize, usize)]) -> (Vec<f64>, Vec<f64>) {
        let f = tch::no_grad(|| self.batch_forward(batch));
        (tensor_to_vec(&f.rho), tensor_to_vec(&f.kl))
    }

    /// One gradient step (rl.md §1.11 loop body).
    pub fn train_step(&mut self) -> Result<(), TrainError> {
        let cfg = &self.cfg;
        let c_max = refer::c_max(cfg.clip_imp_weight, cfg.anneal_rate, self.grad_steps);
        let lr = refer::learning_rate(cfg.learning_rate, cfg.anneal_rate, self.grad_steps);
        let batch_size = cfg.batch_size.min(self.buffer.stored_steps());
        let batch = self.buffer.sample(&mut self.rng, batch_size);
        let nb = batch.len();
        let BatchForward {
            v,
            qret,
            logp_pi,
            rho,
            kl,
        } = self.batch_forward(&batch);
        let cfg = &self.cfg;
        let near = if c_max > 1.0 {
            rho.ge(1.0 / c_max)
                .logical_and(&rho.le(c_max))
                .to_kind(Kind::Float)
        } else {
            rho.ones_like()
        };
        let beta = self.beta;
        let adv = (&qret - &v).detach();
        // Value burn-in: the critic learns the base's values before the policy may move.
        let policy_weight = if self.grad_steps < cfg.value_burn_in_steps {
            0.0
        } else {
            beta
        };
        let policy_loss = -(&near * &rho * &adv * &logp_pi) * policy_weight;
        let trace = rho.clamp_max(1.0);
        let value_loss = match cfg.value_loss {
            ValueLossWeighting::Smarties => (&near * &trace * (&qret - &v).square()) * (0.5 * beta),
            ValueLossWeighting::Korali => (&trace * (&qret - &v).square()) * 0.5,
        };
        let loss = (policy_loss + value_loss + &kl * (1.0 - beta)).mean(Kind::Float);
        let loss_value = loss.double_value(&[]);
        if !loss_value.is_finite() {
            return Err(TrainError::config(
                "learner",
                format!("non-finite loss at gradient step {}", self.grad_steps),
            ));
        }
        loss.backward();
        if cfg.critic_first && self.grad_steps < cfg.value_burn_in_steps {
            self.net.keep_value_row_gradient_only();
        }
        self.adam.step(self.net.params(), lr);

        // Write back V_t, ρ_t, far flags and KL_t (rl.md §1.5).
        let (v_new, rho_new, kl_new) = (tensor_to_vec(&v), tensor_to_vec(&rho), tensor_to_vec(&kl));
        let mut far_in_batch = 0usize;
        let mut needs_last_value: Vec<usize> = Vec::new();
        let mut sweep_from: Vec<(usize, usize)> = Vec::new();
        for (k, &(e, t)) in batch.iter().enumerate() {
            let far = refer::is_far_policy(rho_new[k], c_max);
            far_in_batch += far as usize;
            self.buffer.set_far(e, t, far);
            let ep = self.buffer.episode_mut(e);
            ep.values[t] = v_new[k];
            ep.rho[t] = rho_new[k];
            ep.kl[t] = kl_new[k];
            if t + 1 == ep.len() && !ep.terminal {
                needs_last_value.push(e);
            }
            match sweep_from.last_mut() {
                Some((le, lt)) if *le == e => *lt = (*lt).max(t),
                _ => sweep_from.push((e, t)),
            }
        }
        if !needs_last_value.is_empty() {
            let values: Vec<f64> = needs_last_value
                .iter()
                .map(|&e| self.evaluate_policy(&self.buffer.episodes()[e].states).0)
                .collect();
            for (&e, value) in needs_last_value.iter().zip(values) {
                let ep = self.buffer.episode_mut(e);
                let last = ep.len();
                ep.values[last] = value;
            }
        }
        // Q_{t−1} depends on V_t and ρ_t: sweep each sampled episode from its last sampled step
        // (from T − 1 when V_T was refreshed) down to 0 (rl.md §1.7, S-ICML/Korali).
        for &(e, t) in &sweep_from {
            let from = if needs_last_value.contains(&e) {
                self.buffer.episodes()[e].len() - 1
            } else {
                t
            };
            self.sweep_episode(e, from);
        }

        let rate = self.cfg.beta_rate.unwrap_or_else(|| {
            refer::default_beta_rate(
                self.cfg.batch_size,
                self.cfg.buffer_max_steps,
                self.buffer.stored_steps(),
            )
        });
        self.beta = refer::update_beta(
            self.beta,
            self.buffer.far_fraction(),
            self.cfg.far_policy_target,
            rate,
        );
        self.buffer.evict(self.cfg.buffer_max_steps);
        self.grad_steps += 1;
        self.last_stats = StepStats {
            batch_far_fraction: far_in_batch as f64 / nb as f64,
            mean_kl: kl_new.iter().sum::<f64>() / nb as f64,
            loss: loss_value,
        };
        if self
            .grad_steps
            .is_multiple_of(self.cfg.refresh_every_steps as u64)
        {
            self.refresh(lr, c_max);
        }
        Ok(())
    }

    /// Periodic refresh: normalisation statistics, far flags with the current c_max, all Q^ret.
    fn refresh(&mut self, lr: f64, c_max: f64) {
        self.norm.update_from(&self.buffer, (10.0 * lr).min(1.0));
        for i in 0..self.buffer.episodes().len() {
            for t in 0..self.buffer.episodes()[i].len() {
                let far = refer::is_far_policy(self.buffer.episodes()[i].rho[t], c_max);
                self.buffer.set_far(i, t, far);
            }
            self.sweep_episode(i, usize::MAX);
        }
    }
}

/// What the network reads for one decision: the parameters, the state normalisation and the
/// LSTM window, shared by the learner and its [`Actor`]s.
struct InputView<'a> {
    net: &'a PolicyNet,
    norm: &'a Normaliser,
    bptt_window: usize,
}

impl InputView<'_> {
    /// Network input for the states `history[..=t]` (flattened), one sample.
    fn push_input(&self, history: &[f64], t: usize, flat: &mut Vec<f32>, mask: &mut Vec<f32>) {
        let dim = self.net.shape().obs_dim;
        match self.net.shape().kind {
            NetworkKind::Mlp => self.norm.apply(&history[t * dim..(t + 1) * dim], flat),
            NetworkKind::Lstm => {
                let window = self.bptt_window;
                let used = window.min(t);
                let pad = window - used;
                flat.extend(std::iter::repeat_n(0f32, pad * dim));
                mask.extend(std::iter::repeat_n(0f32, pad));
                for k in t - used..=t {
                    self.norm.apply(&history[k * dim..(k + 1) * dim], flat);
                    mask.push(1.0);
                }
            }
        }
    }

    fn make_input(&self, flat: Vec<f32>, mask: Vec<f32>, batch: usize) -> NetInput {
        let dim = self.net.shape().obs_dim as i64;
        match self.net.shape().kind {
            NetworkKind::Mlp => {
                NetInput::Flat(Tensor::from_slice(&flat).reshape([batch as i64, dim]))
            }
            NetworkKind::Lstm => {
                let steps = self.bptt_window as i64 + 1;
                NetInput::Windows(
                    Tensor::from_slice(&flat).reshape([batch as i64, steps, dim]),
                    Tensor::from_slice(&mask).reshape([batch as i64, steps]),
                )
            }
        }
    }

    /// (V, mean, std) of the policy at the last state of `history` (flattened states).
    fn evaluate(&self, history: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
        let act_dim = self.net.shape().act_dim;
        let t = history.len() / self.net.shape().obs_dim - 1;
        let (mut flat, mut mask) = (Vec::new(), Vec::new());
        self.push_input(history, t, &mut flat, &mut mask);
        let input = self.make_input(flat, mask, 1);
        tch::no_grad(|| {
            let (v, mean) = self.net.forward(&input);
            let mean = mean.clamp(-MAX_PRE_TANH, MAX_PRE_TANH);
            let mut m = vec![0f32; act_dim];
            mean.copy_data(&mut m, act_dim);
            let mut s = vec![0f32; act_dim];
            self.net.sigma().copy_data(&mut s, act_dim);
            (
                v.double_value(&[0]),
                m.into_iter().map(f64::from).collect(),
                s.into_iter().map(f64::from).collect(),
            )
        })
    }
}

/// A stochastic action drawn from an evaluated policy (value, mean, std), the learner's and
/// the actor's alike.
fn sample_act(
    rng: &mut ChaCha8Rng,
    action_map: &ActionMap,
    (value, mean, std): (f64, Vec<f64>, Vec<f64>),
) -> Act {
    let u = policy::sample_pre_tanh(rng, &mean, &std);
    Act {
        action: action_map.to_env(&u),
        u,
        mean,
        std,
        value,
    }
}

/// An empty episode starting at `obs`.
fn new_episode(obs_dim: usize, act_dim: usize, obs: &[f64]) -> Result<Episode, TrainError> {
    if obs.len() != obs_dim {
        return Err(TrainError::config(
            "env.observation",
            format!("observation has {} values, expected {obs_dim}", obs.len()),
        ));
    }
    let values = Vec::with_capacity(256);
    Ok(Episode {
        id: 0,
        obs_dim,
        act_dim,
        states: obs.to_vec(),
        actions: Vec::new(),
        mu_mean: Vec::new(),
        mu_std: Vec::new(),
        rewards: vec![0.0],
        terminal: false,
        values,
        rho: Vec::new(),
        qret: Vec::new(),
        far: Vec::new(),
        kl: Vec::new(),
    })
}

/// Append the transition taken with `act` to `ep`.
fn push_transition(
    ep: &mut Episode,
    act: &Act,
    reward: f64,
    next_obs: &[f64],
) -> Result<(), TrainError> {
    if next_obs.len() != ep.obs_dim {
        return Err(TrainError::config(
            "env.observation",
            "observation length changed",
        ));
    }
    if !reward.is_finite() {
        return Err(TrainError::config(
            "env.reward",
            format!("non-finite reward {reward}"),
        ));
    }
    ep.actions.extend_from_slice(&act.u);
    ep.mu_mean.extend_from_slice(&act.mean);
    ep.mu_std.extend_from_slice(&act.std);
    ep.values.push(act.value);
    ep.rewards.push(reward);
    ep.states.extend_from_slice(next_obs);
    Ok(())
}

/// V-RACER's acting half, detached from the learner: a frozen copy of the policy (parameters and
/// state normalisation as they were when [`Vracer::actor`] made it) with its own sampling stream,
/// recording one episode. It owns no tensor it shares, so it can act on a collector thread while
/// the learner's gradient steps change the learner's parameters.
pub struct Actor {
    net: PolicyNet,
    norm: Normaliser,
    action_map: ActionMap,
    bptt_window: usize,
    rng: ChaCha8Rng,
    current: Option<Episode>,
    finished: Option<Episode>,
}

impl Actor {
    fn view(&self) -> InputView<'_> {
        InputView {
            net: &self.net,
            norm: &self.norm,
            bptt_window: self.bptt_window,
        }
    }

    /// Start recording at observation `obs`.
    pub fn begin_episode(&mut self, obs: &[f64]) -> Result<(), TrainError> {
        let shape = self.net.shape();
        self.current = Some(new_episode(shape.obs_dim, shape.act_dim, obs)?);
        self.finished = None;
        Ok(())
    }

    /// Deterministic action (the mean through tanh) at the last state of `history`.
    pub fn act_deterministic(&self, history: &[f64]) -> Vec<f64> {
        let (_, mean, _) = self.view().evaluate(history);
        self.action_map.to_env(&mean)
    }

    /// A stochastic action for the current state.
    pub fn act(&mut self) -> Act {
        let history = &self.current.as_ref().expect("begin_episode first").states;
        let evaluated = self.view().evaluate(history);
        sample_act(&mut self.rng, &self.action_map, evaluated)
    }

    /// Record the transition taken with `act`; on `end` the episode is finished (its last value
    /// from this policy) and waits for [`Vracer::store_actor_episode`].
    pub fn record(
        &mut self,
        act: &Act,
        reward: f64,
        next_obs: &[f64],
        end: Option<EpisodeEnd>,
    ) -> Result<(), TrainError> {
        let ep = self.current.as_mut().expect("begin_episode first");
        push_transition(ep, act, reward, next_obs)?;
        if let Some(end) = end {
            let mut ep = self.current.take().expect("an episode in progress");
            ep.terminal = end == EpisodeEnd::Terminal;
            let last_value = if ep.terminal {
                0.0
            } else {
                self.view().evaluate(&ep.states).0
            };
            ep.values.push(last_value);
            self.finished = Some(ep);
        }
        Ok(())
    }
}

/// The loss ingredients of one minibatch.
struct BatchForward {
    v: Tensor,
    qret: Tensor,
    logp_pi: Tensor,
    rho: Tensor,
    kl: Tensor,
}

fn tensor_to_vec(t: &Tensor) -> Vec<f64> {
    let n = t.numel();
    let mut out = vec![0f32; n];
    t.detach().copy_data(&mut out, n);
    out.into_iter().map(f64::from).collect()
}

/// File names inside a checkpoint directory.
const STATE_FILE: &str = "learner_state.json";
const TENSOR_FILE: &str = "learner_tensors.ot";

impl Vracer {
    /// Write the learner into `dir` (which must exist): `learner_state.json` (configuration,
    /// buffer, normalisation, β, counters, RNG position, the episode in progress) and
    /// `learner_tensors.ot` (network parameters and Adam moments). The caller makes it atomic.
    pub fn save(&self, dir: &Path) -> Result<(), TrainError> {
        let state = LearnerState {
            cfg: self.cfg.clone(),
            shape: self.net.shape().clone(),
            action_map: self.action_map.clone(),
            buffer: self.buffer.clone(),
            norm: self.norm.clone(),
            beta: self.beta,
            grad_steps: self.grad_steps,
            env_steps: self.env_steps,
            learning_started_at: self.learning_started_at,
            rng: RngState::of(&self.rng),
            adam_steps: self.adam.steps,
            current: self.current.clone(),
            last_stats: self.last_stats,
            actor_rng: Some(RngState::of(&self.actor_rng)),
            adopted_normaliser: self.adopted_normaliser,
        };
        let path = dir.join(STATE_FILE);
        let file = std::fs::File::create(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        serde_json::to_writer(std::io::BufWriter::new(file), &state)
            .map_err(|e| TrainError::checkpoint(&path, e))?;
        let mut named: Vec<(String, Tensor)> = Vec::new();
        for (i, name) in self.net.names().iter().enumerate() {
            named.push((format!("param.{name}"), self.net.params()[i].detach()));
        }
        named.push(("adam.m".into(), self.adam.m.shallow_clone()));
        named.push(("adam.v".into(), self.adam.v.shallow_clone()));
        let path = dir.join(TENSOR_FILE);
        Tensor::save_multi(&named, &path).map_err(|e| TrainError::checkpoint(&path, e))?;
        Ok(())
    }

    /// Read a learner written by [`Vracer::save`].
    pub fn load(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join(STATE_FILE);
        let file = std::fs::File::open(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let mut state: LearnerState = serde_json::from_reader(std::io::BufReader::new(file))
            .map_err(|e| TrainError::checkpoint(&path, e))?;
        state.buffer.rebuild_offsets();
        let mut net = PolicyNet::new(
            state.shape.clone(),
            state.cfg.initial_std,
            state.cfg.output_weight_factor,
            0,
        );
        let path = dir.join(TENSOR_FILE);
        let tensors = Tensor::load_multi(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let map: std::collections::HashMap<String, Tensor> = tensors.into_iter().collect();
        let get = |key: String| -> Result<Tensor, TrainError> {
            map.get(&key)
                .map(|t| t.shallow_clone())
                .ok_or_else(|| TrainError::checkpoint(&path, format!("missing tensor {key}")))
        };
        let names = net.names().to_vec();
        let params: Vec<Tensor> = names
            .iter()
            .map(|n| get(format!("param.{n}")))
            .collect::<Result<_, _>>()?;
        net.load(&params)?;
        let mut adam = Adam::new(
            net.params(),
            state.cfg.adam_beta1,
            state.cfg.adam_beta2,
            state.cfg.adam_eps,
        );
        adam.steps = state.adam_steps;
        adam.m = get("adam.m".into())?;
        adam.v = get("adam.v".into())?;
        let total: usize = net.params().iter().map(|p| p.numel()).sum();
        if adam.m.numel() != total || adam.v.numel() != total {
            return Err(TrainError::checkpoint(
                &path,
                "Adam moments do not match the network",
            ));
        }
        let actor_rng = match &state.actor_rng {
            Some(r) => r.restore()?,
            // Checkpoints from before collectors never used it: any fixed stream will do.
            None => actor_stream(state.rng.seed.iter().fold(0u64, |h, &b| h * 31 + b as u64)),
        };
        Ok(Vracer {
            rng: state.rng.restore()?,
            actor_rng,
            cfg: state.cfg,
            net,
            adam,
            action_map: state.action_map,
            buffer: state.buffer,
            norm: state.norm,
            beta: state.beta,
            grad_steps: state.grad_steps,
            env_steps: state.env_steps,
            learning_started_at: state.learning_started_at,
            current: state.current,
            last_stats: state.last_stats,
            adopted_normaliser: state.adopted_normaliser,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Environment, train_episode};
    use crate::point_mass::PointMass;

    fn collect_without_learning(kind: NetworkKind) -> Vracer {
        let cfg = VracerConfig {
            batch_size: 8,
            buffer_min_steps: 10_000,
            buffer_max_steps: 10_000,
            hidden_sizes: vec![16, 16],
            lstm_units: 8,
            bptt_window: 4,
            ..VracerConfig::default()
        };
        let mut env = PointMass::new(5);
        let mut learner = Vracer::new(cfg, kind, env.obs_dim(), &env.action_bounds(), 11).unwrap();
        for _ in 0..3 {
            train_episode(&mut env, &mut learner).unwrap();
        }
        assert_eq!(learner.grad_steps(), 0);
        learner
    }

    /// Weights trained elsewhere come with their normalisation: the start of learning keeps
    /// its state statistics (and takes the reward scale from the first buffer), where a fresh
    /// learner replaces the identity with the buffer's statistics.
    #[test]
    fn an_adopted_normalisation_survives_the_start_of_learning() {
        let cfg = VracerConfig {
            batch_size: 8,
            buffer_min_steps: 32,
            buffer_max_steps: 10_000,
            hidden_sizes: vec![16, 16],
            ..VracerConfig::default()
        };
        let run = |adopt: Option<Normaliser>| {
            let mut env = PointMass::new(5);
            let mut learner = Vracer::new(
                cfg.clone(),
                NetworkKind::Mlp,
                env.obs_dim(),
                &env.action_bounds(),
                3,
            )
            .unwrap();
            if let Some(norm) = adopt {
                learner.adopt_normaliser(norm);
            }
            while learner.learning_started_at.is_none() {
                train_episode(&mut env, &mut learner).unwrap();
            }
            // the first buffer is what learning started on (no refresh has run yet)
            let mut from_buffer = Normaliser::identity(env.obs_dim());
            from_buffer.update_from(learner.buffer(), 1.0);
            (learner.normaliser().clone(), from_buffer.reward_scale)
        };
        let (fresh, _) = run(None);
        let dim = fresh.mean.len();
        let given = Normaliser {
            mean: vec![0.25; dim],
            std: vec![3.0; dim],
            reward_scale: 1.0,
        };
        let (adopted, its_scale) = run(Some(given.clone()));
        assert_eq!((&adopted.mean, &adopted.std), (&given.mean, &given.std));
        assert_eq!(adopted.reward_scale, its_scale);
        assert_ne!(fresh.mean, given.mean);
        assert_ne!(fresh.reward_scale, 1.0);
    }

    #[test]
    fn the_collector_acts_with_the_policy_before_the_episode_and_trains_what_was_stored() {
        use crate::env::train_episode_with_collector;
        let ratio = 0.5;
        let cfg = VracerConfig {
            batch_size: 8,
            buffer_min_steps: 32,
            buffer_max_steps: 10_000,
            hidden_sizes: vec![16, 16],
            grad_steps_per_env_step: ratio,
            refresh_every_steps: 7,
            collector_thread: true,
            ..VracerConfig::default()
        };
        let mut env = PointMass::new(5);
        let mut learner = Vracer::new(
            cfg,
            NetworkKind::Mlp,
            env.obs_dim(),
            &env.action_bounds(),
            3,
        )
        .unwrap();
        for _ in 0..8 {
            let (env_steps, grad_steps) = (learner.env_steps(), learner.grad_steps());
            let due = learner
                .learning_started_at
                .map_or(0, |s| ((env_steps - s) as f64 * ratio).floor() as u64 + 1);
            let (params, norm) = (learner.net().snapshot(), learner.normaliser().clone());
            train_episode_with_collector(&mut env, &mut learner).unwrap();
            // the gradient steps run beside this episode are those the earlier ones made due
            assert_eq!(learner.grad_steps(), due.max(grad_steps));
            // the episode was acted by the policy as it was before it began
            let ep = learner.buffer().episodes().back().unwrap().clone();
            assert_eq!(learner.env_steps(), env_steps + ep.len() as u64);
            let (now, now_norm) = (learner.net().snapshot(), learner.normaliser().clone());
            learner.net_mut().load(&params).unwrap();
            learner.set_normaliser(norm);
            for t in [0, ep.len() - 1] {
                let (_, mean, std) = learner.evaluate_policy(&ep.states[..(t + 1) * ep.obs_dim]);
                assert_eq!(mean, ep.mu_mean[t * ep.act_dim..(t + 1) * ep.act_dim]);
                assert_eq!(std, ep.mu_std[t * ep.act_dim..(t + 1) * ep.act_dim]);
            }
            learner.net_mut().load(&now).unwrap();
            learner.set_normaliser(now_norm);
        }
        assert!(learner.grad_steps() > 20, "{}", learner.grad_steps());
    }

    #[test]
    fn rho_is_one_and_kl_zero_for_the_behaviour_policy() {
        for kind in [NetworkKind::Mlp, NetworkKind::Lstm] {
            let learner = collect_without_learning(kind);
            let all: Vec<(usize, usize)> = (0..3)
                .flat_map(|e| (0..learner.buffer().episodes()[e].len()).map(move |t| (e, t)))
                .collect();
            let (rho, kl) = learner.importance_weights(&all);
            assert_eq!(rho.len(), 120);
            // equal up to f32 rounding: the batch and the single-state forward passes block the matmul differently
            assert!(
                rho.iter().all(|r| (r - 1.0).abs() < 1e-5),
                "{kind:?}: {rho:?}"
            );
            assert!(kl.iter().all(|k| k.abs() < 1e-6), "{kind:?}: {kl:?}");
        }
    }

    #[test]
    fn far_policy_samples_are_masked_out_of_the_loss() {
        let values =
            |l: &Vracer| -> Vec<Vec<f64>> { l.net.params().iter().map(tensor_to_vec).collect() };
        // β = 1: only the (masked) policy and value terms act, the KL term has weight 0.
        let mut far = collect_without_learning(NetworkKind::Mlp);
        far.beta = 1.0;
        for i in 0..3 {
            // shift every behaviour mean by 5σ-ish: log ρ clamps at +7, ρ = e⁷ > c_max = 5
            for m in far.buffer.episode_mut(i).mu_mean.iter_mut() {
                *m += 5.0;
            }
        }
        let before = values(&far);
        far.train_step().unwrap();
        assert_eq!(
            values(&far),
            before,
            "an all-far minibatch with β = 1 must not move the network"
        );
        assert_eq!(
            far.buffer.far_steps(),
            8,
            "the 8 sampled steps are flagged far"
        );
        assert_eq!(far.last_stats().batch_far_fraction, 1.0);

        let mut near = collect_without_learning(NetworkKind::Mlp);
        near.beta = 1.0;
        let before = values(&near);
        near.train_step().unwrap();
        assert_ne!(values(&near), before, "near-policy samples do move it");
        assert_eq!(near.buffer.far_steps(), 0);
    }

    #[test]
    fn gradient_steps_move_the_policy_and_count_far_samples() {
        let cfg = VracerConfig {
            batch_size: 32,
            buffer_min_steps: 200,
            buffer_max_steps: 400,
            hidden_sizes: vec![16, 16],
            learning_rate: 1e-2,
            ..VracerConfig::default()
        };
        let mut env = PointMass::new(5);
        let mut learner = Vracer::new(cfg, NetworkKind::Mlp, 2, &env.action_bounds(), 11).unwrap();
        for _ in 0..20 {
            train_episode(&mut env, &mut learner).unwrap();
        }
        // 800 env steps, learning from step 200: one gradient step per env step after that
        assert_eq!(learner.grad_steps(), 800 - 200 + 1);
        // FIFO eviction keeps the buffer near N_max
        assert!(learner.buffer().stored_steps() <= 440);
        // the policy moved: old samples now have ρ ≠ 1
        let ep0 = &learner.buffer().episodes()[0];
        let (rho, _) = learner.importance_weights(&[(0, 0), (0, ep0.len() - 1)]);
        assert!(rho.iter().any(|r| *r != 1.0));
        assert!((0.0..=1.0).contains(&learner.beta()));
    }
}
