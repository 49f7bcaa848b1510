//! Hyperparameters of V-RACER with ReF-ER and their defaults (Novati & Koumoutsakos 2019), with the choice made
//! wherever the sources disagree.
//!
//! Base column: the ICML-era smarties settings (S-ICML `settings_VRACER.sh`): η = 1e-4 annealed
//! with A = 5e-7, B = 256, γ = 0.995, λ = 1, C = 4 (c_max starts at 5), D = 0.1, σ₀ = √0.2,
//! 2×128 SoftSign, output weights × 0.1, one gradient step per environment step, BPTT window 16,
//! Adam (0.9, 0.999, ε = f32 ε).
//! Departures, each for a stated reason:
//! - Buffer: N_max = 2^15, training starts at 2^12 stored steps (smarties' own
//!   `VRACER_expensiveData` preset, rl.md §2 "other presets"): the §2 column (2^18 before the
//!   first gradient step) would need ~1000 simulated episodes before learning starts.
//! - β starts at 1e-4 and moves with smarties-HEAD's rate 0.1·B/max(N_max, N_stored) (S-ICML's
//!   fixed 1e-4 rate would keep β ≈ 0 for the first 10⁴ gradient steps, our whole budget).
//! - KL direction: KL(μ‖π), the paper's Rule 2 (smarties computes KL(π‖μ); configurable).
//! - Value loss: smarties' weighting, near-policy samples only, × β·min(1, ρ) (Korali's
//!   unweighted all-sample loss is configurable).
//! - Rewards scaled by 1/√E[r²] without centring (S-ICML), see `norm`.

use crate::TrainError;
use crate::net::Activation;
use crate::policy::KlDirection;
use serde::{Deserialize, Serialize};

/// How the value loss is weighted (rl.md §1.5; the sources disagree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueLossWeighting {
    /// ½ β min(1, ρ) (Q^ret − V)² on near-policy samples only (smarties). The default.
    Smarties,
    /// ½ min(1, ρ) (Q^ret − V)² on every sample, no β (Korali's (V^tbc − V)).
    Korali,
}

/// Every hyperparameter of the learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VracerConfig {
    /// Adam learning rate η.
    pub learning_rate: f64,
    /// Annealing A: η(t) = η/(1 + A t) and c_max(t) = 1 + C/(1 + A t), t in gradient steps.
    pub anneal_rate: f64,
    /// Minibatch size B.
    pub batch_size: usize,
    /// Replay memory size N_max in transitions (FIFO eviction beyond it).
    pub buffer_max_steps: usize,
    /// Transitions stored before the first gradient step (and the first normalisation).
    pub buffer_min_steps: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Retrace λ.
    pub retrace_lambda: f64,
    /// C (`clipImpWeight`); 0 turns ReF-ER's far-policy rule off.
    pub clip_imp_weight: f64,
    /// D: the tolerated fraction of far-policy samples.
    pub far_policy_target: f64,
    /// β at the start.
    pub initial_beta: f64,
    /// β rate; `None` = smarties' 0.1·B/max(N_max, N_stored).
    pub beta_rate: Option<f64>,
    /// Initial exploration std σ₀ (pre-tanh units).
    pub initial_std: f64,
    /// MLP hidden sizes.
    pub hidden_sizes: Vec<usize>,
    /// MLP activation.
    pub activation: Activation,
    /// LSTM units.
    pub lstm_units: usize,
    /// LSTM truncated-BPTT window: the last `bptt_window` observations plus the current one.
    pub bptt_window: usize,
    /// Output-layer weight factor (`outWeightsPrefac`).
    pub output_weight_factor: f64,
    /// Adam β₁.
    pub adam_beta1: f64,
    /// Adam β₂.
    pub adam_beta2: f64,
    /// Adam ε (added to √v̂).
    pub adam_eps: f64,
    /// Gradient steps per environment step (1/`obsPerStep`).
    pub grad_steps_per_env_step: f64,
    /// |log ρ| clamp.
    pub log_rho_clip: f64,
    /// KL direction of the ReF-ER penalty.
    pub kl_direction: KlDirection,
    /// Value-loss weighting.
    pub value_loss: ValueLossWeighting,
    /// Every this many gradient steps: refresh the normalisation (rate min(1, 10 η(t))), re-flag
    /// far-policy samples with the current c_max and recompute every Q^ret.
    pub refresh_every_steps: usize,
    /// Mean rows of the output head start at exactly 0 (a residual starts as its base).
    pub zero_mean_head: bool,
    /// Gradient steps at the start with the policy loss off (the critic's burn-in).
    pub value_burn_in_steps: u64,
    /// During the burn-in only the value row of the output head learns: the shared layers, the
    /// means and σ are held, so a policy loaded from trained weights acts unchanged until its
    /// critic has learned this task's values (with a zero mean head the shared layers do not
    /// move the policy anyway).
    pub critic_first: bool,
    /// Act each training episode on a collector thread beside the gradient steps
    /// ([`crate::env::train_episode_with_collector`]): the acting policy is one episode behind
    /// the learner. Off: one thread, acting with the newest policy (the reference code's order).
    pub collector_thread: bool,
}

impl Default for VracerConfig {
    fn default() -> Self {
        VracerConfig {
            learning_rate: 1e-4,
            anneal_rate: 5e-7,
            batch_size: 256,
            buffer_max_steps: 1 << 15,
            buffer_min_steps: 1 << 12,
            gamma: 0.995,
            retrace_lambda: 1.0,
            clip_imp_weight: 4.0,
            far_policy_target: 0.1,
            initial_beta: 1e-4,
            beta_rate: None,
            initial_std: 0.2f64.sqrt(),
            hidden_sizes: vec![128, 128],
            activation: Activation::SoftSign,
            lstm_units: 128,
            bptt_window: 16,
            output_weight_factor: 0.1,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: f32::EPSILON as f64,
            grad_steps_per_env_step: 1.0,
            log_rho_clip: 7.0,
            kl_direction: KlDirection::MuPi,
            value_loss: ValueLossWeighting::Smarties,
            refresh_every_steps: 1000,
            zero_mean_head: false,
            value_burn_in_steps: 0,
            critic_first: false,
            collector_thread: false,
        }
    }
}

fn positive(field: &str, value: f64) -> Result<(), TrainError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TrainError::config(
            field,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

fn unit_interval(field: &str, value: f64) -> Result<(), TrainError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(TrainError::config(
            field,
            format!("must lie in [0, 1], got {value}"),
        ))
    }
}

impl VracerConfig {
    /// Check every range; the error names the field (prefixed `learner.`).
    pub fn validate(&self) -> Result<(), TrainError> {
        positive("learner.learning_rate", self.learning_rate)?;
        if !(self.anneal_rate.is_finite() && self.anneal_rate >= 0.0) {
            return Err(TrainError::config(
                "learner.anneal_rate",
                "must be finite and >= 0",
            ));
        }
        if self.batch_size == 0 {
            return Err(TrainError::config("learner.batch_size", "must be >= 1"));
        }
        if self.buffer_min_steps < self.batch_size {
            return Err(TrainError::config(
                "learner.buffer_min_steps",
                format!("must be >= batch_size ({})", self.batch_size),
            ));
        }
        if self.buffer_max_steps < self.buffer_min_steps {
            return Err(TrainError::config(
                "learner.buffer_max_steps",
                format!("must be >= buffer_min_steps ({})", self.buffer_min_steps),
            ));
        }
        unit_interval("learner.gamma", self.gamma)?;
        unit_interval("learner.retrace_lambda", self.retrace_lambda)?;
        if !(self.clip_imp_weight.is_finite() && self.clip_imp_weight >= 0.0) {
            return Err(TrainError::config(
                "learner.clip_imp_weight",
                "must be finite and >= 0",
            ));
        }
        unit_interval("learner.far_policy_target", self.far_policy_target)?;
        unit_interval("learner.initial_beta", self.initial_beta)?;
        if let Some(rate) = self.beta_rate {
            positive("learner.beta_rate", rate)?;
            unit_interval("learner.beta_rate", rate)?;
        }
        positive("learner.initial_std", self.initial_std)?;
        if self.hidden_sizes.is_empty() || self.hidden_sizes.contains(&0) {
            return Err(TrainError::config(
                "learner.hidden_sizes",
                "needs >= 1 layer, each >= 1 unit",
            ));
        }
        if self.lstm_units == 0 {
            return Err(TrainError::config("learner.lstm_units", "must be >= 1"));
        }
        positive("learner.output_weight_factor", self.output_weight_factor)?;
        unit_interval("learner.adam_beta1", self.adam_beta1)?;
        unit_interval("learner.adam_beta2", self.adam_beta2)?;
        positive("learner.adam_eps", self.adam_eps)?;
        positive(
            "learner.grad_steps_per_env_step",
            self.grad_steps_per_env_step,
        )?;
        positive("learner.log_rho_clip", self.log_rho_clip)?;
        if self.refresh_every_steps == 0 {
            return Err(TrainError::config(
                "learner.refresh_every_steps",
                "must be >= 1",
            ));
        }
        Ok(())
    }
}
