//! The training run a job executes: [`Trainer`] stabilises the thread once, then runs the job's
//! algorithm one step at a time — `refine` (ILC then CMA-ES, [`crate::refine`]) and/or V-RACER
//! episodes, on the absolute task (the paper's nozzle velocities) or the residual one
//! ([`crate::residual`]) — with periodic deterministic evaluations that keep the policy with the
//! best composite shape score (the untrained one, which on the residual task is its base
//! exactly, is the first candidate). It checkpoints and resumes exactly, and finishes by rolling
//! out the kept policy and every baseline with the pattern metrics and naming the controller
//! with the lowest composite score as the one delivered.

use crate::env::{
    Environment, evaluate_episode, evaluate_episode_with, train_episode,
    train_episode_with_collector,
};
use crate::learner::{EpisodeEnd, Vracer};
use crate::net::NetworkKind;
use crate::norm::Normaliser;
use crate::pretrained::Pretrained;
use crate::{TrainError, VracerConfig};
use pattern::Polyline;
use pattern::metrics::Metrics;
use printing::baselines::{self, Baseline};
use printing::reference::{Plan, TangentReference, run_plan};
use printing::refine::{Refine, RefineConfig, RefinePhase};
use printing::residual::{ContactMirror, ResidualConfig, ResidualEnv};
use printing::{EnvConfig, LeadIn, Observation, PrintingEnv, PrintingError, null_as_inf};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::Tensor;

/// Which algorithm a run uses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// V-RACER with ReF-ER.
    #[default]
    Vracer,
    /// ILC then CMA-ES over the nozzle path, no network.
    Refine,
}

/// What V-RACER's action is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionKind {
    /// The nozzle's velocities (the paper).
    #[default]
    Absolute,
    /// A residual on a base controller's reference point ([`crate::residual`]).
    Residual,
}

/// The base a residual policy moves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BaseKind {
    /// `follow-tangent`.
    #[default]
    FollowTangent,
    /// The `refine` plan (refine runs first, inside the job).
    Refine,
}

/// Where V-RACER's network starts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitKind {
    /// Fresh weights (the mean head zero: the base exactly).
    #[default]
    Scratch,
    /// The pretrained generalist's weights ([`crate::pretrained`]), where they fit.
    Pretrained,
}

/// What a run started from, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InitReport {
    /// What the job asked for.
    pub requested: InitKind,
    /// What V-RACER's network started from.
    pub policy_init: InitKind,
    /// Whether the pretrained writer gave a zero-shot path (the `pretrained` controller).
    pub zero_shot: bool,
    /// Why the network did not start from the pretrained weights (`None` when it did, or when
    /// scratch was asked for).
    pub reason: Option<String>,
    /// SHA-256 of the pretrained weights file used.
    pub weights_sha256: Option<String>,
    /// The dead band ([`ResidualConfig::deadband`]) of the writer's zero-shot print, chosen on
    /// this target from [`ZERO_SHOT_DEADBANDS`] and the writer's own, with each smoothing
    /// ([`choose_zero_shot_filter`]: the best composite of the prints that beat follow-lagged
    /// on all three measures and score no worse than follow-tangent, else the best composite).
    #[serde(default)]
    pub deadband: Option<f64>,
    /// The smoothing ([`ResidualConfig::smoothing`]) of the writer's zero-shot print, chosen
    /// with the dead band ([`ZERO_SHOT_SMOOTHINGS`] and the writer's own).
    #[serde(default)]
    pub smoothing: Option<f64>,
    /// The dead band a policy started from the writer fine-tunes through: that of the writer's
    /// best-composite print on this target, as it is or averaged with its mirror image (the
    /// network trains as it is through it, from that print's score; the zero-shot print's too,
    /// unless that one was chosen for beating follow-lagged); `None` when the policy did not
    /// start from the writer.
    #[serde(default)]
    pub fine_tune_deadband: Option<f64>,
    /// The smoothing a policy started from the writer fine-tunes through, chosen with
    /// [`fine_tune_deadband`](Self::fine_tune_deadband).
    #[serde(default)]
    pub fine_tune_smoothing: Option<f64>,
    /// The share of the lag the zero-shot print's base turns with the target's tangent
    /// ([`ResidualConfig::lag_turn`]): 1 (follow-tangent, the writer's own) unless a base print
    /// of [`ZERO_SHOT_LAG_TURNS`] did better on this target ([`choose_lag_turn`]); `None`
    /// without a zero-shot print and in results written before it existed.
    #[serde(default)]
    pub lag_turn: Option<f64>,
    /// The share of the lag turned by the base a policy started from the writer fine-tunes on,
    /// chosen with [`fine_tune_deadband`](Self::fine_tune_deadband).
    #[serde(default)]
    pub fine_tune_lag_turn: Option<f64>,
    /// Whether the zero-shot print's writer acted by the mean of its action and its mirror
    /// image's ([`ZeroShotFilter::mirror_averaged`]); every pair and base is printed both ways.
    /// A policy started from the writer fine-tunes it as it is. `None` without a zero-shot
    /// print and in results written before it existed.
    #[serde(default)]
    pub mirror_averaged: Option<bool>,
    /// Whether the zero-shot print's base kept the steady lag, without the snapshot's lateral
    /// part ([`ZeroShotFilter::steady_lag`]); `None` without a zero-shot print and in results
    /// written before it existed.
    #[serde(default)]
    pub steady_lag: Option<bool>,
    /// Whether the base a policy started from the writer fine-tunes on keeps the steady lag,
    /// chosen with [`fine_tune_deadband`](Self::fine_tune_deadband).
    #[serde(default)]
    pub fine_tune_steady_lag: Option<bool>,
    /// The share of the lag turned by the base this run's policy acts on (and its refine plan
    /// refines): chosen from the base prints of [`TrainConfig::base_lag_turns`] and
    /// follow-tangent ([`choose_base_lag_turn`]), or the writer's fine-tune base, or the one the
    /// configuration fixed; `None` for the absolute action (no base) and in results written
    /// before it existed.
    #[serde(default)]
    pub base_lag_turn: Option<f64>,
    /// Whether the policy started from the writer held the writer still while its critic burned
    /// in ([`TrainConfig::fine_tune_critic_first`], else the writer's manifest); `None` where the
    /// policy did not start from the writer and in results written before it existed.
    #[serde(default)]
    pub fine_tune_critic_first: Option<bool>,
}

/// The dead bands the writer's zero-shot print tries on each target, beside the one its
/// manifest names ([`choose_zero_shot_filter`] picks the zero-shot path among them). The writer
/// corrects follow-tangent everywhere, and where the base is already right (a straight, a
/// gentle arc) the small corrections only wave; a band of 0.05 or 0.15 of each bound keeps the
/// base there and the big corrections elsewhere; 0.3 keeps only the writer's largest
/// corrections, which is what lays best where the writer is least sure (at 8 cm, outside its
/// training heights, it is the band chosen most). Each band costs one more print of the target
/// per smoothing (BENCHMARKS.md "Dead bands" and "A wider dead band").
pub const ZERO_SHOT_DEADBANDS: [f64; 4] = [0.0, 0.05, 0.15, 0.3];

/// The smoothings ([`ResidualConfig::smoothing`]) the zero-shot print tries with each dead
/// band, beside the writer's own. The filter slows the writer's corrections: on one target a
/// slower writer registers the trace better or lays a truer shape, on another a quicker one;
/// which is best varies from target to target at every height (BENCHMARKS.md "Smoothing").
/// Each costs one more print per band: 20 prints with the bands, a few seconds at most.
pub const ZERO_SHOT_SMOOTHINGS: [f64; 5] = [0.0, 0.3, 0.5, 0.7, 0.85];

/// The shares of the lag ([`ResidualConfig::lag_turn`]) whose base prints a job compares with
/// follow-tangent's before its zero-shot print ([`choose_lag_turn`]). Where the thread lags far
/// behind the nozzle (8 cm), follow-tangent swings the whole lag round every bend faster than
/// the speed bound lets it and kinks, and follow-lagged cuts every bend: on 15 of 20 held-out
/// curves at 8 cm, one of these blends or follow-tangent, chosen per curve, beats follow-lagged
/// on all three measures at no worse a composite than follow-tangent's, against 6 for
/// follow-tangent alone (BENCHMARKS.md "Turning part of the lag"). At 2 and 5 cm follow-tangent's composite is the best of them on 14 to 17 of 20.
/// Three prints of the base without the writer, a small share of the first result's time.
pub const ZERO_SHOT_LAG_TURNS: [f64; 3] = [0.25, 0.5, 0.75];

/// The pairs of dead band and smoothing whose prints (on every base, both ways) a job's zero-shot
/// choice makes first, for its first result ([`Trainer::with_pretrained_and_first_look`]): 8 of
/// the 20, so 40 % of the prints. Chosen on the 6.5–10 cm curves and presets of distribution
/// seed 2000 (neither the writers' training seeds nor the held-out bench's), by dropping one
/// pair at a time where that cost the fewest cases beating follow-lagged on all three measures
/// or within 1 % of follow-tangent, then the least composite. On the held-out curves at 2, 5 and
/// 8 cm the first look beats follow-lagged on all three on as many as the whole choice does,
/// at a composite 3–11 % higher (BENCHMARKS.md "A first look at the zero-shot prints").
pub const ZERO_SHOT_FIRST_PAIRS: [(f64, f64); 8] = [
    (0.0, 0.3),
    (0.0, 0.5),
    (0.0, 0.7),
    (0.0, 0.85),
    (0.05, 0.7),
    (0.15, 0.0),
    (0.15, 0.3),
    (0.3, 0.85),
];

/// The writer's first zero-shot print, made from the first look's prints
/// ([`ZERO_SHOT_FIRST_PAIRS`]) while the rest of the choice's prints are still to be made.
pub struct FirstZeroShot<'a> {
    /// The print (controller `pretrained`), its deposit recorded.
    pub rollout: &'a Rollout,
    /// The task it was printed on (the run's target, lead-in and nozzle).
    pub env: &'a PrintingEnv,
    /// What the run starts from so far: the first print's filter and base; the fine-tune's
    /// (`fine_tune_*`) are not chosen yet.
    pub init: &'a InitReport,
    /// The prints it was chosen from.
    pub prints: usize,
    /// All the prints the choice makes ([`Trainer::zero_shot`] is the best of them).
    pub of: usize,
}

/// Whether the zero-shot print tries the writer as it is, and averaged with its mirror image
/// ([`ZeroShotFilter::mirror_averaged`]), through every pair and base: the averaged writer
/// lays a straight line straight where the writer drifts, and its print was the zero-shot one
/// on 42 of 54 held-out cases at 2 and 5 cm and 44 of 81 at 6.5–10 cm (BENCHMARKS.md "The
/// writer averaged with its mirror image"). It doubles the writer's prints; the stabilisation
/// and the base prints before them stay.
pub const ZERO_SHOT_MIRRORINGS: [bool; 2] = [false, true];

/// Whether the zero-shot print tries the writer's own base on the snapshot's lag and, for a
/// writer on follow-tangent, on the steady lag ([`ZeroShotFilter::steady_lag`]), through every
/// pair, both ways. On the held-out bench this made the zero-shot path beat follow-lagged on all
/// three measures on every preset at 2 and 5 cm (BENCHMARKS.md "The lateral lag at the
/// snapshot"); it adds half as many prints again.
pub const ZERO_SHOT_STEADY_LAGS: [bool; 2] = [false, true];

/// How the writer's zero-shot print filters its actions (the dead band and the smoothing) and
/// the base it acts on (the share of the lag turned), chosen on the target
/// ([`choose_zero_shot_filter`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZeroShotFilter {
    /// [`ResidualConfig::deadband`].
    pub deadband: f64,
    /// [`ResidualConfig::smoothing`].
    pub smoothing: f64,
    /// [`ResidualConfig::lag_turn`].
    pub lag_turn: f64,
    /// Whether the writer acts by the mean of its action and its mirror image's: the action it
    /// takes on the task reflected across the trace's tangent, reflected back
    /// ([`ContactMirror`]). Nothing in the physics has a handedness, but the writer learnt a
    /// little of one: on a straight line its mean normal rate is not zero and the trace drifts
    /// sideways. Averaged with its mirror image it acts exactly symmetrically, so on a target
    /// that is its own mirror image (a line) the print is too.
    pub mirror_averaged: bool,
    /// Whether the base keeps the steady lag ([`ResidualConfig::steady_lag`]): the lead-in's
    /// along its line, without the snapshot's lateral part, which the thread does not keep
    /// (at 2 cm the writer on the snapshot's lag lays a line 40 µm beside the target, like
    /// every controller on it). The writer was trained on the snapshot's lag, and over curves
    /// the two are level within noise, so its own base is printed on both.
    pub steady_lag: bool,
}

impl InitReport {
    fn scratch(requested: InitKind, reason: Option<String>) -> Self {
        InitReport {
            requested,
            policy_init: InitKind::Scratch,
            zero_shot: false,
            reason,
            weights_sha256: None,
            deadband: None,
            smoothing: None,
            fine_tune_deadband: None,
            fine_tune_smoothing: None,
            lag_turn: None,
            fine_tune_lag_turn: None,
            mirror_averaged: None,
            steady_lag: None,
            fine_tune_steady_lag: None,
            base_lag_turn: None,
            fine_tune_critic_first: None,
        }
    }
}

/// Everything a training run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The printing environment.
    pub env: EnvConfig,
    /// Learner hyperparameters.
    pub learner: VracerConfig,
    /// Network kind.
    pub network: NetworkKind,
    /// Episodes to train.
    pub episodes: usize,
    /// Seed of every random stream.
    pub seed: u64,
    /// Deterministic evaluation every this many episodes (0 = only at the start and the end).
    pub eval_every: usize,
    /// libtorch intra-op threads (`None` = leave libtorch's default).
    pub torch_threads: Option<usize>,
    /// Speed of the `follow` baseline, m/s (default 0.005).
    pub follow_speed_m_s: f64,
    /// The algorithm.
    #[serde(default)]
    pub algorithm: Algorithm,
    /// V-RACER's action (absolute in checkpoints written before residuals existed).
    #[serde(default)]
    pub action: ActionKind,
    /// The residual's base.
    #[serde(default)]
    pub base: BaseKind,
    /// Settings of refine (the algorithm, or the residual's base).
    #[serde(default)]
    pub refine: RefineConfig,
    /// Settings of the residual task.
    #[serde(default)]
    pub residual: ResidualConfig,
    /// Where V-RACER's network starts (scratch in checkpoints written before it existed).
    #[serde(default)]
    pub init: InitKind,
    /// The shares of the lag whose bases the run prints before it starts, keeping the best
    /// composite of them and follow-tangent as the base refine refines and a policy trained
    /// from scratch corrects ([`choose_base_lag_turn`]; it sets
    /// [`residual.lag_turn`](ResidualConfig::lag_turn)). Empty: `residual.lag_turn` as given
    /// (and in checkpoints written before it existed). A policy started from the pretrained
    /// writer fine-tunes on the base of the writer's best print instead.
    #[serde(default)]
    pub base_lag_turns: Vec<f64>,
    /// Whether the kept policy's final print is also made averaged with its mirror image, the
    /// better of the two by composite being the `policy` path (residual task, contact
    /// observation; [`TrainOutcome::policy_mirror_averaged`]). True in a job, and in
    /// checkpoints written before it existed.
    #[serde(default = "mirror_averaged_policy_default")]
    pub mirror_averaged_policy: bool,
    /// Whether a policy started from the pretrained writer holds still through the value
    /// burn-in ([`VracerConfig::critic_first`], with the writer's input normalisation kept):
    /// its critic learns this target's values of the writer's own roll-outs before the policy
    /// moves. `None` (a job's): as the writer's manifest says
    /// ([`crate::pretrained::FineTuneRecipe`], off in both shipped ones). `Some(false)` in
    /// checkpoints written while it was a plain switch, off in jobs.
    #[serde(default)]
    pub fine_tune_critic_first: Option<bool>,
}

fn mirror_averaged_policy_default() -> bool {
    true
}

/// Episodes of a default job (two-second windows and whole prints of the residual task).
pub const JOB_DEFAULT_EPISODES: usize = 300;

/// Gradient steps with the policy loss off at the start of a residual run: the critic first
/// learns the values of the base (≈ 50 two-second windows at 0.5 steps a decision).
pub const RESIDUAL_VALUE_BURN_IN_STEPS: u64 = 1000;

impl TrainConfig {
    /// What a job spec with every training field left to its default trains (the worker's
    /// conversion gives exactly this; its tests check it): refine first, then V-RACER as a
    /// residual on the refine plan with the contact-frame observation, a 0.05 s decision period,
    /// 0.5 gradient steps a decision, γ = 0.98, σ₀ = 0.15, a zero mean head and a 1000-step
    /// value burn-in. `env` keeps its own observation unless it is the absolute task's.
    pub fn job_default(mut env: EnvConfig, seed: u64) -> TrainConfig {
        env.observation = Observation::Contact;
        let decision_steps = (0.05f64.max(env.control_period_s) / env.control_period_s)
            .round()
            .max(1.0) as usize;
        TrainConfig {
            env,
            learner: VracerConfig {
                learning_rate: 1e-4,
                batch_size: 256,
                gamma: 0.98,
                hidden_sizes: vec![128, 128],
                buffer_max_steps: 65_536,
                buffer_min_steps: 1024,
                initial_std: 0.15,
                clip_imp_weight: 4.0,
                far_policy_target: 0.1,
                grad_steps_per_env_step: 0.5,
                zero_mean_head: true,
                value_burn_in_steps: RESIDUAL_VALUE_BURN_IN_STEPS,
                ..VracerConfig::default()
            },
            network: NetworkKind::Mlp,
            episodes: JOB_DEFAULT_EPISODES,
            seed,
            eval_every: 10,
            torch_threads: None,
            follow_speed_m_s: 0.005,
            algorithm: Algorithm::Vracer,
            action: ActionKind::Residual,
            base: BaseKind::Refine,
            refine: RefineConfig::default(),
            residual: ResidualConfig {
                decision_steps,
                ..ResidualConfig::default()
            },
            init: InitKind::Pretrained,
            base_lag_turns: ZERO_SHOT_LAG_TURNS.to_vec(),
            mirror_averaged_policy: true,
            fine_tune_critic_first: None,
        }
    }

    /// Whether the run computes a refine plan.
    pub fn uses_refine(&self) -> bool {
        self.algorithm == Algorithm::Refine
            || (self.action == ActionKind::Residual && self.base == BaseKind::Refine)
    }

    /// Whether V-RACER episodes are trained.
    pub fn uses_vracer(&self) -> bool {
        self.algorithm == Algorithm::Vracer
    }

    /// Steps of the whole run: refine's (ILC iterations and CMA-ES generations) then V-RACER's
    /// episodes.
    pub fn total_steps(&self) -> usize {
        let refine = if self.uses_refine() {
            self.refine.total_steps()
        } else {
            0
        };
        let vracer = if self.uses_vracer() { self.episodes } else { 0 };
        refine + vracer
    }

    /// Check every range.
    pub fn validate(&self) -> Result<(), TrainError> {
        self.env.validate()?;
        self.learner.validate()?;
        if !(self.follow_speed_m_s.is_finite() && self.follow_speed_m_s > 0.0) {
            return Err(TrainError::config(
                "follow_speed_m_s",
                "must be finite and > 0",
            ));
        }
        if self.torch_threads == Some(0) {
            return Err(TrainError::config("torch_threads", "must be >= 1"));
        }
        self.refine.validate()?;
        self.residual.validate()?;
        if let Some(i) = self
            .base_lag_turns
            .iter()
            .position(|a| !(a.is_finite() && (0.0..=1.0).contains(a)))
        {
            return Err(TrainError::config(
                "base_lag_turns",
                format!(
                    "entry {i} must be in [0, 1] (the share of the lag turned with the tangent), got {}",
                    self.base_lag_turns[i]
                ),
            ));
        }
        if self.action == ActionKind::Absolute && self.env.observation == Observation::Contact {
            return Err(TrainError::config(
                "env.observation",
                "`contact` is the residual action's observation (it reads the base's reference)",
            ));
        }
        Ok(())
    }
}

/// One step's progress: a V-RACER episode, an ILC iteration or a CMA-ES generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// 0-based step index over the whole run.
    pub episode: usize,
    /// "vracer", "ilc" or "cma-es".
    #[serde(default = "vracer_phase")]
    pub phase: String,
    /// Sum of rewards (m², ≤ 0).
    pub episode_return: f64,
    /// Control steps.
    pub length_steps: usize,
    /// Printed arc length at the end, m.
    pub printed_length_m: f64,
    /// ReF-ER β after the episode.
    pub beta: f64,
    /// Fraction of the replay memory flagged far-policy.
    pub far_policy_fraction: f64,
    /// Mean policy σ (pre-tanh).
    pub sigma: f64,
    /// Wall time of this episode including its gradient steps and evaluation, s.
    pub wall_time_s: f64,
    /// Return of the deterministic evaluation run after this episode, when one was due; for a
    /// refine step, of the new best plan when the step found one.
    pub eval_return: Option<f64>,
    /// Mean deviation of that evaluation over the common arc length, m.
    pub eval_mean_deviation_m: Option<f64>,
    /// Best evaluation return so far (the untrained policy is evaluated at the start; −∞,
    /// written `null`, before the first evaluation).
    #[serde(deserialize_with = "null_as_neg_inf")]
    pub best_return: f64,
    /// Whether the episode ended on an invalid height or a simulator failure.
    pub terminal: bool,
    /// Gradient steps so far.
    pub grad_steps: u64,
    /// Composite shape score of this step's evaluation (V-RACER) or of its best roll-out
    /// (refine), m.
    #[serde(default)]
    pub eval_composite_score_m: Option<f64>,
    /// Best composite score so far (of the kept policy, or of the refine plan), m.
    #[serde(default)]
    pub best_composite_score_m: Option<f64>,
}

/// JSON has no infinities: serde_json writes them as `null`, and these read `null` back as the
/// infinity it stood for (best-so-far values before anything was scored).
fn null_as_neg_inf<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NEG_INFINITY))
}

fn vracer_phase() -> String {
    "vracer".into()
}

/// The controller a result delivers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Delivered {
    /// "policy" or a baseline's name.
    pub controller: String,
    /// Its composite shape score, m (`null` when nothing could be scored).
    #[serde(deserialize_with = "null_as_inf")]
    pub composite_score_m: f64,
}

/// One recorded run for the result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// "policy" | "follow" | "follow-lagged" | "follow-tangent" | "refine".
    pub name: String,
    /// Points laid from the snapshot on, [x, y, t, radius] (m, m, s, m).
    pub deposited: Vec<[f64; 4]>,
    /// Nozzle path [t, x, y, z, φ, θ] every control period (s, m, m, m, rad, rad).
    pub nozzle: Vec<[f64; 6]>,
    /// Metrics against the placed target.
    pub metrics: Metrics,
    /// Printing time of the run (from the snapshot), s.
    pub print_time_s: f64,
    /// The run's return.
    pub episode_return: f64,
}

/// The result of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// The job's learned controller, deterministic: the kept V-RACER policy, or the refine plan
    /// when the algorithm is refine.
    pub policy: Rollout,
    /// `follow`, `follow-lagged`, `follow-tangent`, and `refine` when a refine plan was the
    /// residual's base.
    pub baselines: Vec<Rollout>,
    /// The algorithm that made `policy`.
    #[serde(default)]
    pub algorithm: Algorithm,
    /// The controller with the lowest composite score: its path is the job's G-code.
    #[serde(default = "delivered_policy")]
    pub delivered: Delivered,
    /// Every episode's report.
    pub reward_curve: Vec<EpisodeReport>,
    /// The target as used (placed at the contact point).
    pub target: Polyline,
    /// The direction the target as given leaves its start in, rad from +x
    /// ([`printing::start_heading_rad`]): the simulator's frame is the given one turned by
    /// minus this, and the G-code and pattern.svg turn it back, so the printer lays the target
    /// as it was drawn (0 in results written before it existed).
    #[serde(default)]
    pub target_heading_rad: f64,
    /// Episodes trained.
    pub episodes_done: usize,
    /// The stabilisation's measurements.
    pub lead_in: LeadIn,
    /// Episode after which the kept policy was evaluated (None: the untrained one).
    pub best_episode: Option<usize>,
    /// The delivered path replayed open loop 20 times with 5% multiplicative noise on every
    /// velocity command (seeded by the job's seed): how a printer's small speed errors move
    /// the print (`None` in results written before it existed).
    #[serde(default)]
    pub noise_robustness: Option<printing::robustness::NoiseStudy>,
    /// The nozzle velocities' density over sampled training episodes (`None` without V-RACER
    /// episodes, and in results written before it existed).
    #[serde(default)]
    pub action_density: Option<ActionDensity>,
    /// What the run started from (`None` in results written before pretrained weights).
    #[serde(default)]
    pub init: Option<InitReport>,
    /// Whether `policy` is the kept policy averaged with its mirror image (that print scored
    /// better than the policy's own; [`TrainConfig::mirror_averaged_policy`]); false in results
    /// written before it existed.
    #[serde(default)]
    pub policy_mirror_averaged: bool,
}

/// How many V-RACER episodes the action density samples (evenly spread, the last included).
pub const ACTION_DENSITY_EPISODES: usize = 12;
/// Bins per axis of the action density (odd: zero velocity is a bin's centre).
pub const ACTION_DENSITY_BINS: usize = 15;

/// The density of the nozzle's planar velocities over training (the seed paper's Fig. 2A-iii):
/// for sampled V-RACER training episodes, a histogram of (vx, vy) over [−v_max, v_max]² from
/// the nozzle's motion in each control step (whatever the action space: on the residual task
/// the velocities the servo commanded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionDensity {
    /// Bins per axis.
    pub bins: usize,
    /// The range's half-width, the nozzle's speed bound, m/s.
    pub max_speed_m_s: f64,
    /// The sampled episodes, in order.
    pub episodes: Vec<ActionDensityEpisode>,
}

/// One sampled episode's histogram.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionDensityEpisode {
    /// The V-RACER episode (0-based, as `best_episode`).
    pub episode: usize,
    /// Counts, row-major: row = vy bin (from −v_max up), column = vx bin (from −v_max).
    pub counts: Vec<u32>,
}

/// The histogram of a recorded nozzle path's planar velocities.
fn velocity_histogram(nozzle: &[[f64; 6]], max_speed_m_s: f64, bins: usize) -> Vec<u32> {
    let mut counts = vec![0u32; bins * bins];
    let bin = |v: f64| {
        let u = ((v / max_speed_m_s + 1.0) / 2.0 * bins as f64).floor();
        (u.max(0.0) as usize).min(bins - 1)
    };
    for w in nozzle.windows(2) {
        let dt = w[1][0] - w[0][0];
        if dt > 0.0 {
            let (vx, vy) = ((w[1][1] - w[0][1]) / dt, (w[1][2] - w[0][2]) / dt);
            counts[bin(vy) * bins + bin(vx)] += 1;
        }
    }
    counts
}

/// Noisy replays of the delivered path in every result.
pub const NOISE_RUNS: usize = 20;
/// Their relative noise on each velocity component.
pub const NOISE_RELATIVE: f64 = 0.05;

fn delivered_policy() -> Delivered {
    Delivered {
        controller: "policy".into(),
        composite_score_m: f64::INFINITY,
    }
}

impl TrainOutcome {
    /// Every rollout: the policy, then the baselines.
    pub fn rollouts(&self) -> impl Iterator<Item = &Rollout> {
        std::iter::once(&self.policy).chain(&self.baselines)
    }

    /// The rollout of the delivered controller (the policy when the name is unknown).
    pub fn delivered_rollout(&self) -> &Rollout {
        self.rollouts()
            .find(|r| r.name == self.delivered.controller)
            .unwrap_or(&self.policy)
    }
}

#[derive(Serialize, Deserialize)]
struct TrainerState {
    config: TrainConfig,
    episodes_done: usize,
    reward_curve: Vec<EpisodeReport>,
    #[serde(deserialize_with = "null_as_neg_inf")]
    best_return: f64,
    best_episode: Option<usize>,
    #[serde(default = "infinite", deserialize_with = "null_as_inf")]
    best_score_m: f64,
    #[serde(default)]
    refine: Option<Refine>,
    /// The kept policy's normalisation (checkpoints from before it was kept: the learner's).
    #[serde(default)]
    best_norm: Option<Normaliser>,
    #[serde(default)]
    action_density: Vec<ActionDensityEpisode>,
    /// What the policy's network started from (`None` in checkpoints written before it was
    /// kept): a resumed run reports that, not whichever writer it resumes beside.
    #[serde(default)]
    policy_start: Option<PolicyStart>,
}

impl InitReport {
    /// Where this run's policy started, as a checkpoint records it.
    fn policy_start(&self) -> PolicyStart {
        match (&self.policy_init, &self.weights_sha256) {
            (InitKind::Pretrained, Some(sha)) => PolicyStart::Writer(sha.clone()),
            _ => PolicyStart::Scratch,
        }
    }
}

/// Where a checkpointed policy's network started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum PolicyStart {
    Scratch,
    /// The writer whose weights file has this SHA-256.
    Writer(String),
}

fn infinite() -> f64 {
    f64::INFINITY
}

const TRAINER_STATE: &str = "trainer_state.json";
const BEST_POLICY: &str = "best_policy.ot";

/// The task V-RACER acts on.
enum Task {
    /// The paper's: the nozzle's velocities.
    Absolute(Box<PrintingEnv>),
    /// A residual on a plan of the follow-tangent reference.
    Residual(Box<ResidualEnv>),
}

impl Task {
    fn printing(&self) -> &PrintingEnv {
        match self {
            Task::Absolute(env) => env.as_ref(),
            Task::Residual(env) => env.inner(),
        }
    }

    fn printing_mut(&mut self) -> &mut PrintingEnv {
        match self {
            Task::Absolute(env) => env.as_mut(),
            Task::Residual(env) => env.inner_mut(),
        }
    }

    fn environment(&mut self) -> &mut (dyn Environment + Send) {
        match self {
            Task::Absolute(env) => env.as_mut(),
            Task::Residual(env) => env.as_mut(),
        }
    }
}

/// A training run.
pub struct Trainer {
    cfg: TrainConfig,
    task: Task,
    reference: TangentReference,
    learner: Vracer,
    refine: Option<Refine>,
    episodes_done: usize,
    reward_curve: Vec<EpisodeReport>,
    best_return: f64,
    best_score_m: f64,
    best_episode: Option<usize>,
    best_params: Vec<Tensor>,
    /// The normalisation the kept policy was evaluated with: it acts through both.
    best_norm: Normaliser,
    /// The sampled episodes' velocity histograms so far.
    action_density: Vec<ActionDensityEpisode>,
    /// The pretrained writer's zero-shot print on follow-tangent (its own copy of the task).
    zero_shot: Option<Rollout>,
    /// Baseline prints already made for the zero-shot choice. Each print runs from the
    /// lead-in's snapshot and is deterministic, so [`Trainer::finish`] reports these instead
    /// of printing them again.
    baseline_prints: Vec<Rollout>,
    /// The rivals and base prints of the target, once made ([`Trainer::rivals_and_bases`]).
    rivals_and_bases: Option<(Option<ZeroShotRivals>, Vec<BasePrint>)>,
    init: InitReport,
    /// Where the policy's network started, as checkpoints record it.
    policy_start: PolicyStart,
    /// Whether the final print of the kept policy was the mirror-averaged one.
    policy_mirror_averaged: bool,
}

fn apply_threads(cfg: &TrainConfig) {
    if let Some(n) = cfg.torch_threads {
        tch::set_num_threads(n as i32);
    }
    tch::manual_seed(cfg.seed as i64);
}

/// What one deterministic evaluation of the current policy gave.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    episode_return: f64,
    mean_deviation_m: f64,
    composite_score_m: f64,
}

/// Whether `print` is better than `rival` on mean deviation, Hausdorff distance and curvature
/// error ε, each strictly (a tie is not better).
pub fn beats_on_all_three(
    print: &pattern::metrics::Metrics,
    rival: &pattern::metrics::Metrics,
) -> bool {
    print.mean_deviation_m < rival.mean_deviation_m
        && print.hausdorff_m < rival.hausdorff_m
        && print.curvature_error < rival.curvature_error
}

/// The simple controllers' prints of the target that the zero-shot print is chosen against
/// ([`choose_zero_shot_filter`]).
#[derive(Debug, Clone)]
pub struct ZeroShotRivals {
    /// Follow-lagged's print: a print of the writer that beats it on all three measures is
    /// preferred.
    pub follow_lagged: pattern::metrics::Metrics,
    /// Follow-tangent's composite score, m: a print preferred for beating follow-lagged must
    /// score no worse than the base the writer corrects (the preference may not cost that much).
    pub follow_tangent_composite_m: f64,
}

/// What [`choose_zero_shot_filter`] chose on a target.
#[derive(Debug, Clone, Copy)]
pub struct ZeroShotChoice {
    /// The zero-shot print's filter: of the prints that beat follow-lagged's on all three
    /// measures ([`beats_on_all_three`]) and score no worse than follow-tangent's composite,
    /// the best by composite score; where none does, or no rivals were given, the best by
    /// composite of all.
    pub print: ZeroShotFilter,
    /// The filter of the print with the best composite score of all, with `mirror_averaged`
    /// false: a policy started from the writer fine-tunes through it (the network acts as it
    /// is), since its training keeps the best composite, and starts from that print's score.
    pub fine_tune: ZeroShotFilter,
    /// The evaluation of the best print (the started policy's first candidate), as it is or
    /// averaged with its mirror image.
    fine_tune_evaluation: Evaluation,
    /// The evaluation of the writer as it is through `fine_tune`: the first candidate of a run
    /// that does not print its kept policy averaged ([`TrainConfig::mirror_averaged_policy`]).
    fine_tune_plain_evaluation: Evaluation,
}

impl ZeroShotChoice {
    /// The composite score, m, of a policy started from the writer at its start: the writer's
    /// best print, through [`fine_tune`](Self::fine_tune) as it is or averaged.
    pub fn fine_tune_start_composite_m(&self) -> f64 {
        self.fine_tune_evaluation.composite_score_m
    }
}

/// One print of the writer through one pair of dead band and smoothing.
struct ZeroShotCandidate {
    filter: ZeroShotFilter,
    metrics: Option<pattern::metrics::Metrics>,
    evaluation: Evaluation,
}

/// The prints [`choose_zero_shot_filter`] makes of the target: every pair of a dead band from
/// `deadbands` and a smoothing from `smoothings`, each list with the writer's own (from
/// `writer`) added, smaller values first, on the base of each share of the lag in `lag_turns`
/// and the writer's own, as it is and (where the task has a mirror and `mirrorings` asks)
/// averaged with its mirror image; never empty. Their order settles ties.
#[allow(clippy::too_many_arguments)]
fn zero_shot_filters(
    env: &ResidualEnv,
    writer: &ResidualConfig,
    deadbands: &[f64],
    smoothings: &[f64],
    mirrorings: &[bool],
    steady_lags: &[bool],
    lag_turns: &[f64],
) -> Vec<ZeroShotFilter> {
    let with_own = |own: f64, list: &[f64]| {
        let mut all = vec![own];
        all.extend_from_slice(list);
        all.sort_by(f64::total_cmp);
        all.dedup();
        all
    };
    let smoothings = with_own(writer.smoothing, smoothings);
    let deadbands = with_own(writer.deadband, deadbands);
    // the writer's own base first: a tie keeps it
    let mut turns = vec![writer.lag_turn];
    turns.extend(lag_turns.iter().filter(|&&a| a != writer.lag_turn));
    turns.dedup();
    // the writer as it is first (a tie keeps it), and mirror-averaged only where the task has
    // a mirror (the contact observation)
    let mut mirrorings: Vec<bool> = std::iter::once(false)
        .chain(
            mirrorings
                .iter()
                .copied()
                .filter(|&m| m && env.contact_mirror().is_some()),
        )
        .collect();
    mirrorings.dedup();
    // every base on the snapshot's lag (what the writer was trained on) first, then, for a
    // writer on follow-tangent, that base on the steady lag too, where that differs. For the
    // 6.5–10 cm writer, on half the lag, the steady lag raised one held-out curve of 60 and no
    // preset while its 50 % more prints took the first result at 10 cm from 9 to 17 s on 2
    // cores (BENCHMARKS.md "The lateral lag at the snapshot"), so it is not printed there.
    let mut bases: Vec<(f64, bool)> = turns.iter().map(|&a| (a, false)).collect();
    if steady_lags.contains(&true) && writer.lag_turn == 1.0 && env.reference().steady_lag_differs()
    {
        bases.push((writer.lag_turn, true));
    }
    mirrorings
        .iter()
        .flat_map(|&mirror_averaged| {
            let (deadbands, smoothings) = (&deadbands, &smoothings);
            bases.iter().flat_map(move |&(lag_turn, steady_lag)| {
                deadbands.iter().flat_map(move |&deadband| {
                    smoothings.iter().map(move |&smoothing| ZeroShotFilter {
                        deadband,
                        smoothing,
                        lag_turn,
                        mirror_averaged,
                        steady_lag,
                    })
                })
            })
        })
        .collect()
}

/// Print the target with `policy` through each of `filters`. The prints are independent and
/// each is deterministic, so they run on one copy of `env` per core, in order within each, and
/// come back in the order of `filters`: the same candidates as one after the other, in about
/// half the time on 2 cores (a job's first result waits for its first look's).
fn print_candidates(
    env: &mut ResidualEnv,
    policy: &Vracer,
    filters: &[ZeroShotFilter],
) -> Result<Vec<ZeroShotCandidate>, TrainError> {
    if filters.is_empty() {
        return Ok(Vec::new());
    }
    let frames = policy.input_frames();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(filters.len());
    let per_thread = filters.len().div_ceil(threads.max(1));
    let mut chunks = filters.chunks(per_thread);
    let here = chunks.next().unwrap_or(&[]);
    // The tensors of `policy` cannot be shared between threads: each other thread acts
    // through a frozen copy of it (the same parameters, so the same actions).
    let elsewhere: Vec<_> = chunks
        .map(|chunk| (chunk, env.clone(), policy.frozen_copy()))
        .collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = elsewhere
            .into_iter()
            .map(|(chunk, mut own, actor)| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&filter| {
                            print_zero_shot_candidate(
                                &mut own,
                                |h| actor.act_deterministic(h),
                                filter,
                                frames,
                            )
                        })
                        .collect::<Result<Vec<_>, TrainError>>()
                })
            })
            .collect();
        let mut candidates = here
            .iter()
            .map(|&filter| {
                print_zero_shot_candidate(env, |h| policy.act_deterministic(h), filter, frames)
            })
            .collect::<Result<Vec<_>, TrainError>>()?;
        for handle in handles {
            let printed = handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))?;
            candidates.extend(printed);
        }
        Ok(candidates)
    })
}

/// One print of the target through `filter`, acting by `act` (a policy that reads the last
/// `frames` observations).
fn print_zero_shot_candidate(
    env: &mut ResidualEnv,
    act: impl Fn(&[f64]) -> Vec<f64>,
    filter: ZeroShotFilter,
    frames: usize,
) -> Result<ZeroShotCandidate, TrainError> {
    let summary = print_through(env, act, filter, frames)?;
    let (metrics, composite_score_m) = env.inner().scored();
    Ok(ZeroShotCandidate {
        filter,
        evaluation: Evaluation {
            episode_return: summary.episode_return,
            mean_deviation_m: metrics.as_ref().map_or(f64::NAN, |m| m.mean_deviation_m),
            composite_score_m,
        },
        metrics: metrics.ok(),
    })
}

/// Set `env` to act through `filter` and print the whole target by `act` (a policy reading
/// the last `frames` observations), averaged with its mirror image where the filter says so.
fn print_through(
    env: &mut ResidualEnv,
    act: impl Fn(&[f64]) -> Vec<f64>,
    filter: ZeroShotFilter,
    frames: usize,
) -> Result<crate::env::EpisodeSummary, TrainError> {
    env.set_lag_turn(filter.lag_turn)?;
    env.set_steady_lag(filter.steady_lag)?;
    env.set_deadband(filter.deadband)?;
    env.set_smoothing(filter.smoothing)?;
    env.begin_evaluation();
    let mirror = env
        .contact_mirror()
        .filter(|_| filter.mirror_averaged)
        .map(|m| (m, env.obs_dim()));
    evaluate_acting(env, act, mirror, frames)
}

/// A whole deterministic print of `env` by `act` (a policy reading the last `frames`
/// observations), averaged with its mirror image where `mirror` (with the observation's
/// length) is given.
fn evaluate_acting<E: Environment + ?Sized>(
    env: &mut E,
    act: impl Fn(&[f64]) -> Vec<f64>,
    mirror: Option<(ContactMirror, usize)>,
    frames: usize,
) -> Result<crate::env::EpisodeSummary, TrainError> {
    match mirror {
        None => evaluate_episode_with(env, act),
        Some((mirror, dim)) => evaluate_episode_with(env, |h| {
            mirror_averaged_action(&act, mirror, dim, frames, h)
        }),
    }
}

/// The mean of `act`'s action on `history` (observations of `dim` values) and of its action
/// on the mirror image of the last `frames` of them, mirrored back.
fn mirror_averaged_action(
    act: &impl Fn(&[f64]) -> Vec<f64>,
    mirror: ContactMirror,
    dim: usize,
    frames: usize,
    history: &[f64],
) -> Vec<f64> {
    let own = act(history);
    let start = history.len().saturating_sub(frames * dim);
    let mut reflected = history[start..].to_vec();
    for obs in reflected.chunks_mut(dim) {
        mirror.observation(obs);
    }
    let mut image = act(&reflected);
    mirror.action(&mut image);
    own.iter().zip(&image).map(|(a, b)| 0.5 * (a + b)).collect()
}

/// The writer's zero-shot print of `env`'s target by `policy` through `filter` (the
/// [`ZeroShotChoice::print`] of [`choose_zero_shot_filter`]); `env` is left acting through it.
pub fn print_zero_shot(
    env: &mut ResidualEnv,
    policy: &Vracer,
    filter: ZeroShotFilter,
) -> Result<crate::env::EpisodeSummary, TrainError> {
    let frames = policy.input_frames();
    print_through(env, |h| policy.act_deterministic(h), filter, frames)
}

/// The two pairs of [`ZeroShotChoice`] among `candidates` (not empty): the first of the best
/// composite, of all and of those preferred against `rivals` ([`ZeroShotChoice::print`]).
fn choose_among(
    candidates: &[ZeroShotCandidate],
    rivals: Option<&ZeroShotRivals>,
) -> ZeroShotChoice {
    // `min_by` keeps the first of equal minima
    fn best<'a>(
        list: impl Iterator<Item = &'a ZeroShotCandidate>,
    ) -> Option<&'a ZeroShotCandidate> {
        list.min_by(|a, b| {
            a.evaluation
                .composite_score_m
                .total_cmp(&b.evaluation.composite_score_m)
        })
    }
    let overall = best(candidates.iter()).expect("at least the writer's own pair");
    let beating = rivals.and_then(|rivals| {
        best(candidates.iter().filter(|c| {
            c.evaluation.composite_score_m <= rivals.follow_tangent_composite_m
                && c.metrics
                    .as_ref()
                    .is_some_and(|m| beats_on_all_three(m, &rivals.follow_lagged))
        }))
    });
    let fine_tune = ZeroShotFilter {
        mirror_averaged: false,
        ..overall.filter
    };
    ZeroShotChoice {
        print: beating.unwrap_or(overall).filter,
        // The network trains as it is (it cannot act mirror-averaged) through the best print's
        // filter, and starts from that print's score: the kept policy's final print is made
        // both ways ([`Trainer::finish`]), so where no evaluation beats it, the policy
        // delivers the writer's best print.
        fine_tune,
        fine_tune_evaluation: overall.evaluation,
        fine_tune_plain_evaluation: candidates
            .iter()
            .find(|c| c.filter == fine_tune)
            .map_or(overall.evaluation, |c| c.evaluation),
    }
}

/// One print of a target by the base reference turning the share `lag_turn` of the lag
/// ([`ResidualConfig::lag_turn`]), with no residual.
#[derive(Debug, Clone)]
pub struct BasePrint {
    /// The share of the lag the base turns with the target's tangent.
    pub lag_turn: f64,
    /// The print's metrics.
    pub metrics: pattern::metrics::Metrics,
    /// Its composite score, m (finite).
    pub composite_m: f64,
}

/// The prints of `env`'s target by the base turning each share in `lag_turns` other than 1
/// (follow-tangent, which the rivals print), in order, those that cannot be scored left out.
/// Each print is deterministic; they run on up to one thread per core.
pub fn print_bases(env: &PrintingEnv, lag_turns: &[f64]) -> Vec<BasePrint> {
    let mut turns: Vec<f64> = lag_turns.iter().copied().filter(|&a| a != 1.0).collect();
    turns.dedup();
    let print = |lag_turn: f64| {
        let reference = TangentReference::new(env).with_lag_turn(lag_turn);
        let mut base = env.clone();
        base.set_recording(false);
        run_plan(&mut base, &reference, &Plan::default());
        let (metrics, composite_m) = base.scored();
        Some(BasePrint {
            lag_turn,
            metrics: metrics.ok()?,
            composite_m,
        })
        .filter(|p| p.composite_m.is_finite())
    };
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, turns.len().max(1));
    let per_thread = turns.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = turns
            .chunks(per_thread)
            .map(|chunk| scope.spawn(move || chunk.iter().map(|&a| print(a)).collect::<Vec<_>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| {
                h.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
            .flatten()
            .collect()
    })
}

/// `min_by` keeps the first of equal minima.
fn best_base<'a>(bases: impl Iterator<Item = &'a BasePrint>) -> Option<&'a BasePrint> {
    bases.min_by(|a, b| a.composite_m.total_cmp(&b.composite_m))
}

/// The base the writer's zero-shot print also tries, besides its own (follow-tangent): of
/// `bases` (the prints of the target by the bases turning other shares of the lag,
/// [`print_bases`]), the best composite among those that beat `rivals`' follow-lagged on all
/// three measures and score no worse than follow-tangent, else the best composite where it is
/// below follow-tangent's; `None` where none is, or without rivals. The writer's residual was
/// trained on follow-tangent, and on such a base it still corrects the same lag and coil; its
/// prints on both bases are compared ([`choose_zero_shot_filter`]), so trying the base can
/// only add candidates.
pub fn choose_lag_turn(bases: &[BasePrint], rivals: Option<&ZeroShotRivals>) -> Option<f64> {
    let rivals = rivals?;
    let tangent = rivals.follow_tangent_composite_m;
    let within = || bases.iter().filter(|p| p.composite_m <= tangent);
    best_base(within().filter(|p| beats_on_all_three(&p.metrics, &rivals.follow_lagged)))
        .or_else(|| best_base(within().filter(|p| p.composite_m < tangent)))
        .map(|p| p.lag_turn)
}

/// The base the writer's zero-shot prints try besides its own (`writer_lag_turn`): the one
/// [`choose_lag_turn`] picks from the other `bases`; where it picks none, follow-tangent for a
/// writer trained on a blend (the 6.5–10 cm one: at 6.5 cm follow-tangent still prints many
/// curves best), else none. `None` without rivals.
pub fn second_zero_shot_lag_turn(
    writer_lag_turn: f64,
    bases: &[BasePrint],
    rivals: Option<&ZeroShotRivals>,
) -> Option<f64> {
    let others: Vec<BasePrint> = bases
        .iter()
        .filter(|p| p.lag_turn != writer_lag_turn)
        .cloned()
        .collect();
    choose_lag_turn(&others, rivals)
        .or_else(|| (writer_lag_turn != 1.0 && rivals.is_some()).then_some(1.0))
}

/// A blend becomes a run's own base only where its print's composite is at most this share of
/// follow-tangent's: on a straight line every base prints the same to the nanometre, and such
/// a tie should keep follow-tangent, the base jobs have always had. Where the blends matter
/// (8 cm) they print 30–70 % below follow-tangent.
pub const BASE_LAG_TURN_MARGIN: f64 = 0.99;

/// The share of the lag turned by a run's own base (what refine refines and a policy trained
/// from scratch corrects): the best composite of `bases` where it is at most
/// [`BASE_LAG_TURN_MARGIN`] × follow-tangent's `tangent_composite_m`, else 1 (follow-tangent).
/// Both learners start from the base itself and keep the best they find, so a better-printing
/// base is a better start: at 8 cm the blends print most curves far better than follow-tangent
/// (BENCHMARKS.md "Turning part of the lag").
pub fn choose_base_lag_turn(bases: &[BasePrint], tangent_composite_m: f64) -> f64 {
    let bar = BASE_LAG_TURN_MARGIN * tangent_composite_m;
    best_base(bases.iter().filter(|p| p.composite_m <= bar)).map_or(1.0, |p| p.lag_turn)
}

/// Print the target with `policy` (the writer) through every pair of a dead band from
/// `deadbands` and a smoothing from `smoothings` (each list with the writer's own, from
/// `writer`, added), and choose two pairs ([`ZeroShotChoice`]): the best by composite score (a
/// tie: the earlier pair, smaller values first), and the zero-shot print's, which is the best
/// by composite among the prints that beat `rivals`' follow-lagged on all three measures and
/// score no worse than its follow-tangent. A print better than the simple controller on every
/// measure is preferred to one that trades a worse ε for a lower composite, so long as it is no
/// worse than the writer's base (BENCHMARKS.md "A zero-shot print that beats follow-lagged").
/// Every pair is printed on the writer's own base and on the one [`choose_lag_turn`] picks
/// besides ([`second_zero_shot_lag_turn`]), if any, and, where `mirrorings` holds `true`, also
/// by the writer averaged with its mirror image ([`ZeroShotFilter::mirror_averaged`]; a
/// fine-tune's network acts as it is, through the best print's pair), and, where `steady_lags`
/// holds `true` and the writer's own base is follow-tangent, on that base on the steady lag
/// ([`ZeroShotFilter::steady_lag`]). `env` is left acting through the
/// zero-shot print's pair and base ([`print_zero_shot`] makes that print proper). Jobs pass
/// [`ZERO_SHOT_DEADBANDS`], [`ZERO_SHOT_SMOOTHINGS`], [`ZERO_SHOT_MIRRORINGS`],
/// [`ZERO_SHOT_STEADY_LAGS`], the bases of [`ZERO_SHOT_LAG_TURNS`] and the two baselines' prints.
#[allow(clippy::too_many_arguments)]
pub fn choose_zero_shot_filter(
    env: &mut ResidualEnv,
    policy: &Vracer,
    writer: &ResidualConfig,
    deadbands: &[f64],
    smoothings: &[f64],
    mirrorings: &[bool],
    steady_lags: &[bool],
    bases: &[BasePrint],
    rivals: Option<&ZeroShotRivals>,
) -> Result<ZeroShotChoice, TrainError> {
    choose_zero_shot_filter_after_a_first_look(
        env,
        policy,
        writer,
        &ZeroShotLists {
            deadbands,
            smoothings,
            mirrorings,
            steady_lags,
        },
        bases,
        rivals,
        None,
    )
}

/// The lists of dead bands, smoothings, mirrorings and lags a zero-shot choice tries
/// ([`choose_zero_shot_filter`]).
#[derive(Debug, Clone, Copy)]
pub struct ZeroShotLists<'a> {
    /// The dead bands (the writer's own is added).
    pub deadbands: &'a [f64],
    /// The smoothings (the writer's own is added).
    pub smoothings: &'a [f64],
    /// Whether to print the writer as it is (always) and averaged with its mirror image.
    pub mirrorings: &'a [bool],
    /// Whether to print the writer's own base on the steady lag too.
    pub steady_lags: &'a [bool],
}

/// A first look at a zero-shot choice: the prints through `pairs` (dead band, smoothing) are
/// made first, on every base and both ways, and `then` is called with `env` acting through the
/// best of those alone (chosen by the same rule), before the other prints are made.
pub struct FirstLook<'a> {
    /// The pairs of the first prints.
    pub pairs: &'a [(f64, f64)],
    /// Called once: with the task, the first look's choice, the prints it was chosen from and
    /// all the choice prints. Where `pairs` hold every pair or none, it is called with the
    /// whole choice.
    #[allow(clippy::type_complexity)]
    pub then: &'a mut dyn FnMut(
        &mut ResidualEnv,
        &ZeroShotChoice,
        usize,
        usize,
    ) -> Result<(), TrainError>,
}

/// [`choose_zero_shot_filter`] with `lists`, making the prints of `first`'s pairs first and
/// handing their choice to it ([`FirstLook`]). The whole choice is the same as without a first
/// look: every print is deterministic and the candidates are weighed in the same order.
#[allow(clippy::too_many_arguments)]
pub fn choose_zero_shot_filter_after_a_first_look(
    env: &mut ResidualEnv,
    policy: &Vracer,
    writer: &ResidualConfig,
    lists: &ZeroShotLists<'_>,
    bases: &[BasePrint],
    rivals: Option<&ZeroShotRivals>,
    first: Option<FirstLook<'_>>,
) -> Result<ZeroShotChoice, TrainError> {
    let turns: Vec<f64> = second_zero_shot_lag_turn(writer.lag_turn, bases, rivals)
        .into_iter()
        .collect();
    let filters = zero_shot_filters(
        env,
        writer,
        lists.deadbands,
        lists.smoothings,
        lists.mirrorings,
        lists.steady_lags,
        &turns,
    );
    let (early, late): (Vec<usize>, Vec<usize>) = (0..filters.len()).partition(|&i| {
        first.as_ref().is_some_and(|first| {
            first
                .pairs
                .contains(&(filters[i].deadband, filters[i].smoothing))
        })
    });
    let split = !early.is_empty() && !late.is_empty();
    let mut first = first;
    let candidates = match first.as_mut() {
        Some(first) if split => {
            let pick = |indices: &[usize]| indices.iter().map(|&i| filters[i]).collect::<Vec<_>>();
            let printed_early = print_candidates(env, policy, &pick(&early))?;
            let look = choose_among(&printed_early, rivals);
            act_through(env, look.print)?;
            (first.then)(env, &look, early.len(), filters.len())?;
            let printed_late = print_candidates(env, policy, &pick(&late))?;
            // back in the order of `filters`, which settles ties
            let mut slots: Vec<Option<ZeroShotCandidate>> =
                (0..filters.len()).map(|_| None).collect();
            for (i, c) in early
                .iter()
                .zip(printed_early)
                .chain(late.iter().zip(printed_late))
            {
                slots[*i] = Some(c);
            }
            slots.into_iter().flatten().collect()
        }
        _ => print_candidates(env, policy, &filters)?,
    };
    let choice = choose_among(&candidates, rivals);
    act_through(env, choice.print)?;
    if let Some(first) = first.filter(|_| !split) {
        // the first look's pairs are all of them, or none: its choice is the whole one
        (first.then)(env, &choice, filters.len(), filters.len())?;
    }
    Ok(choice)
}

/// The writer's zero-shot print through `filter` ([`print_zero_shot`]) with its deposit and
/// nozzle path recorded: the `pretrained` controller's rollout.
fn recorded_zero_shot(
    env: &mut ResidualEnv,
    policy: &Vracer,
    filter: ZeroShotFilter,
) -> Result<Rollout, TrainError> {
    env.inner_mut().set_recording(true);
    let summary = print_zero_shot(env, policy, filter)?;
    let rollout = rollout_of(env.inner(), "pretrained", summary.episode_return);
    env.inner_mut().set_recording(false);
    rollout
}

/// Leave `env` acting through `filter`.
fn act_through(env: &mut ResidualEnv, filter: ZeroShotFilter) -> Result<(), TrainError> {
    env.set_lag_turn(filter.lag_turn)?;
    env.set_steady_lag(filter.steady_lag)?;
    env.set_deadband(filter.deadband)?;
    env.set_smoothing(filter.smoothing)?;
    Ok(())
}

impl Trainer {
    /// Validate, stabilise the thread once, build the task and the network, evaluate the
    /// untrained policy (on the residual task: its base, exactly).
    pub fn new(cfg: TrainConfig) -> Result<Self, TrainError> {
        Self::with_pretrained(cfg, None)
    }

    /// [`new`](Self::new), with the pretrained weights a `training.init: pretrained` run may
    /// start from: where they fit, their zero-shot print is rolled out first (the `pretrained`
    /// controller, [`zero_shot`](Self::zero_shot)) and, on the follow-tangent base, V-RACER
    /// fine-tunes them; where they fit but for the height, the zero-shot print is made and the
    /// policy trains from scratch; [`init`](Self::init) says what was used and why.
    pub fn with_pretrained(
        cfg: TrainConfig,
        pretrained: Option<&Pretrained>,
    ) -> Result<Self, TrainError> {
        Self::with_pretrained_and_first_look(cfg, pretrained, &mut |_| {})
    }

    /// [`with_pretrained`](Self::with_pretrained), handing `on_first` the writer's first
    /// zero-shot print as soon as it is made ([`FirstZeroShot`]): the best of the prints
    /// through [`ZERO_SHOT_FIRST_PAIRS`], seconds before the rest of the choice's prints are
    /// made and the zero-shot path ([`zero_shot`](Self::zero_shot)) is the best of them all. A
    /// job sends it as its first result. Not called without a zero-shot print.
    pub fn with_pretrained_and_first_look(
        cfg: TrainConfig,
        pretrained: Option<&Pretrained>,
        on_first: &mut dyn FnMut(FirstZeroShot<'_>),
    ) -> Result<Self, TrainError> {
        let mut trainer = Self::build(cfg)?;
        let started_from_writer = trainer.attach_pretrained(pretrained, None, on_first)?;
        trainer.policy_start = trainer.init.policy_start();
        if started_from_writer.is_none() {
            trainer.adopt_best_base()?;
        }
        trainer.init.base_lag_turn = trainer.has_base().then_some(trainer.cfg.residual.lag_turn);
        if trainer.refine_pending() {
            // The untrained policy is evaluated once refine has given the base.
            return Ok(trainer);
        }
        // A policy started from the writer prints what the zero-shot run printed: no need to
        // print it twice.
        let eval = match started_from_writer {
            Some(eval) => eval,
            None => trainer.evaluate()?,
        };
        trainer.best_return = eval.episode_return;
        trainer.best_score_m = eval.composite_score_m;
        Ok(trainer)
    }

    fn build(cfg: TrainConfig) -> Result<Self, TrainError> {
        cfg.validate()?;
        apply_threads(&cfg);
        let env = PrintingEnv::new(cfg.env.clone())?;
        let reference = TangentReference::new(&env)
            .with_lag_turn(cfg.residual.lag_turn)
            .with_steady_lag(cfg.residual.steady_lag);
        let task = match cfg.action {
            ActionKind::Absolute => Task::Absolute(Box::new(env)),
            ActionKind::Residual => Task::Residual(Box::new(ResidualEnv::new(
                env,
                cfg.residual.clone(),
                Plan::default(),
                cfg.seed,
            )?)),
        };
        let mut task = task;
        let (obs_dim, bounds) = {
            let e = task.environment();
            (e.obs_dim(), e.action_bounds())
        };
        let learner = Vracer::new(cfg.learner.clone(), cfg.network, obs_dim, &bounds, cfg.seed)?;
        let refine = cfg
            .uses_refine()
            .then(|| Refine::new(cfg.refine.clone(), cfg.seed));
        Ok(Trainer {
            best_params: learner.net().snapshot(),
            best_norm: learner.normaliser().clone(),
            cfg,
            task,
            reference,
            learner,
            refine,
            episodes_done: 0,
            reward_curve: Vec::new(),
            action_density: Vec::new(),
            best_return: f64::NEG_INFINITY,
            best_score_m: f64::INFINITY,
            best_episode: None,
            zero_shot: None,
            baseline_prints: Vec::new(),
            rivals_and_bases: None,
            init: InitReport::scratch(InitKind::Scratch, None),
            policy_start: PolicyStart::Scratch,
            policy_mirror_averaged: false,
        })
    }

    /// Decide the run's start (see [`with_pretrained`](Self::with_pretrained)); `resumed`:
    /// the checkpoint's record of where its policy started, when resuming (the weights are then
    /// not loaded: the checkpoint has its own; `Some(None)` for a checkpoint without a record).
    /// Returns the zero-shot print's evaluation when the learner now holds the weights (it is
    /// then the untrained policy's evaluation too).
    fn attach_pretrained(
        &mut self,
        pretrained: Option<&Pretrained>,
        resumed: Option<Option<&PolicyStart>>,
        on_first: &mut dyn FnMut(FirstZeroShot<'_>),
    ) -> Result<Option<Evaluation>, TrainError> {
        let requested = self.cfg.init;
        if requested == InitKind::Scratch {
            self.init = InitReport::scratch(requested, None);
            return Ok(None);
        }
        let Some(weights) = pretrained else {
            self.init = InitReport::scratch(
                requested,
                Some("no pretrained weights were given to this run".into()),
            );
            return Ok(None);
        };
        // The writer acts on the target's tangent reference (follow-tangent or a blend of the
        // lag) whatever this run's base is.
        let mut probe = self.cfg.clone();
        probe.base = BaseKind::FollowTangent;
        // Outside the writer's heights, and only there, its zero-shot print is still made: it
        // competes for delivery like every other print: the 2–5 cm writer's, on the held-out
        // bench at 6.5, 8 and 10 cm, was within 1 % of follow-tangent's composite or better on
        // 59 of 60 curves (BENCHMARKS.md "Turning part of the lag"). The policy is not started from
        // weights trained at other heights.
        let mut outside_heights = None;
        if let Err(reason) = weights.fits(&probe) {
            let mut inside = probe.clone();
            inside.env.height_m = weights.manifest().height_range_m[0];
            if weights.fits(&inside).is_err() {
                self.init = InitReport::scratch(requested, Some(reason));
                return Ok(None);
            }
            outside_heights = Some(reason);
        }
        let mut env = ResidualEnv::new(
            self.task.printing().clone(),
            self.cfg.residual.clone(),
            Plan::default(),
            self.cfg.seed,
        )?;
        if env.obs_dim() != weights.manifest().network.obs_dim {
            self.init = InitReport::scratch(
                requested,
                Some(format!(
                    "the pretrained writer reads {} observations; this job's task has {}",
                    weights.manifest().network.obs_dim,
                    env.obs_dim()
                )),
            );
            return Ok(None);
        }
        let policy = weights.learner(
            self.cfg.learner.clone(),
            &env.action_bounds(),
            self.cfg.seed,
        )?;
        // The zero-shot print is chosen against follow-lagged's and follow-tangent's prints of
        // the same target. A resumed run gets the same pairs again: the prints are
        // deterministic.
        let would_fine_tune = self.cfg.base == BaseKind::FollowTangent
            && self.cfg.action == ActionKind::Residual
            && outside_heights.is_none();
        // A resumed policy that started from scratch or from another writer (the shipped ones
        // changed under a running job, or `--pretrained` did) goes on as it was.
        let weights_sha = &weights.manifest().weights_sha256;
        let started_elsewhere = match resumed.flatten() {
            Some(PolicyStart::Scratch) => Some("scratch".to_string()),
            Some(PolicyStart::Writer(sha)) if sha != weights_sha => {
                Some(format!("another writer (weights sha256 {sha})"))
            }
            _ => None,
        };
        let on_base = would_fine_tune && started_elsewhere.is_none();
        let loaded = on_base && resumed.is_none();
        let critic_first = self
            .cfg
            .fine_tune_critic_first
            .unwrap_or(weights.manifest().fine_tune.critic_first);
        let report = |print: ZeroShotFilter, fine_tune: Option<ZeroShotFilter>| {
            InitReport {
            requested,
            policy_init: if on_base {
                InitKind::Pretrained
            } else {
                InitKind::Scratch
            },
            zero_shot: true,
            reason: match (&outside_heights, would_fine_tune, &started_elsewhere) {
                (Some(heights), _, _) => Some(format!(
                    "{heights}: its zero-shot path (controller `pretrained`) is still offered, and the policy trains from scratch"
                )),
                (None, true, Some(start)) => Some(format!(
                    "the checkpoint's policy started from {start}, and it goes on from there; the zero-shot path (controller `pretrained`) is this writer's"
                )),
                (None, false, _) => Some(
                    "this run's residual is on the refine plan and the pretrained writer acts on a base that follows the target (follow-tangent or a blend of the lag): it gave the zero-shot path (controller `pretrained`) and the policy trains from scratch".to_string()
                ),
                (None, true, None) => None,
            },
            weights_sha256: Some(weights_sha.clone()),
            deadband: Some(print.deadband),
            smoothing: Some(print.smoothing),
            fine_tune_deadband: fine_tune.filter(|_| on_base).map(|f| f.deadband),
            fine_tune_smoothing: fine_tune.filter(|_| on_base).map(|f| f.smoothing),
            lag_turn: Some(print.lag_turn),
            fine_tune_lag_turn: fine_tune.filter(|_| on_base).map(|f| f.lag_turn),
            mirror_averaged: Some(print.mirror_averaged),
            steady_lag: Some(print.steady_lag),
            fine_tune_steady_lag: fine_tune.filter(|_| on_base).map(|f| f.steady_lag),
            base_lag_turn: None,
            fine_tune_critic_first: on_base.then_some(critic_first),
        }
        };
        // The zero-shot print is chosen against follow-lagged's and follow-tangent's prints of
        // the same target. A resumed run gets the same pairs again: the prints are
        // deterministic.
        let (rivals, bases) = self.rivals_and_bases();
        let bases: Vec<BasePrint> = bases
            .into_iter()
            .filter(|p| ZERO_SHOT_LAG_TURNS.contains(&p.lag_turn))
            .collect();
        // The first look's print, made (with the deposit recorded) as soon as its prints are
        // chosen from: the run's first result ([`FirstZeroShot`]); the whole choice's print
        // where that is another.
        let mut first_print: Option<(ZeroShotFilter, Rollout)> = None;
        let mut then = |env: &mut ResidualEnv,
                        look: &ZeroShotChoice,
                        prints: usize,
                        of: usize|
         -> Result<(), TrainError> {
            let rollout = recorded_zero_shot(env, &policy, look.print)?;
            // where the first look is the whole choice, the run's zero-shot path is its only
            // result
            if prints < of {
                let provisional = report(look.print, None);
                on_first(FirstZeroShot {
                    rollout: &rollout,
                    env: env.inner(),
                    init: &provisional,
                    prints,
                    of,
                });
            }
            first_print = Some((look.print, rollout));
            Ok(())
        };
        let choice = choose_zero_shot_filter_after_a_first_look(
            &mut env,
            &policy,
            &weights.manifest().residual,
            &ZeroShotLists {
                deadbands: &ZERO_SHOT_DEADBANDS,
                smoothings: &ZERO_SHOT_SMOOTHINGS,
                mirrorings: &ZERO_SHOT_MIRRORINGS,
                steady_lags: &ZERO_SHOT_STEADY_LAGS,
            },
            &bases,
            rivals.as_ref(),
            Some(FirstLook {
                pairs: &ZERO_SHOT_FIRST_PAIRS,
                then: &mut then,
            }),
        )?;
        let zero_shot = match first_print {
            Some((filter, rollout)) if filter == choice.print => rollout,
            _ => recorded_zero_shot(&mut env, &policy, choice.print)?,
        };
        let filter = choice.fine_tune;
        if loaded {
            // the policy started from the writer acts through the best-composite pair (a
            // resumed one through its checkpoint's, which is that pair again)
            self.cfg.residual.deadband = filter.deadband;
            self.cfg.residual.smoothing = filter.smoothing;
            self.set_base_lag_turn(filter.lag_turn)?;
            self.set_base_steady_lag(filter.steady_lag)?;
            if let Task::Residual(task) = &mut self.task {
                task.set_deadband(filter.deadband)?;
                task.set_smoothing(filter.smoothing)?;
            }
            weights.load_into(&mut self.learner)?;
            if critic_first {
                // Through the burn-in the writer acts as it printed (its layers and its input
                // normalisation held) while only its value row learns this target's values;
                // its shared layers otherwise move with the critic's loss and the policy with
                // them (BENCHMARKS.md "The critic first").
                self.cfg.learner.critic_first = true;
                self.learner.hold_policy_through_burn_in();
                let norm = self.learner.normaliser().clone();
                self.learner.adopt_normaliser(norm);
            }
            // The writer's σ shrank over pretraining (about 0.13 of each bound in the shipped
            // one); a fine-tune with it explores too little around the writer in its few
            // hundred episodes. It explores like a fresh run instead (BENCHMARKS.md
            // "Fine-tuning from the writer, exploring afresh"); its mean, and so every
            // evaluation, is the writer's.
            self.learner.net_mut().set_std(self.cfg.learner.initial_std);
            self.best_params = self.learner.net().snapshot();
            self.best_norm = self.learner.normaliser().clone();
        }
        self.init = report(choice.print, Some(filter));
        self.zero_shot = Some(zero_shot);
        let start = if self.cfg.mirror_averaged_policy {
            choice.fine_tune_evaluation
        } else {
            choice.fine_tune_plain_evaluation
        };
        Ok(loaded.then_some(start))
    }

    /// Whether the run acts on a base reference: a residual policy, or a refine plan.
    fn has_base(&self) -> bool {
        self.cfg.action == ActionKind::Residual || self.cfg.uses_refine()
    }

    /// Take the best of the base prints of [`TrainConfig::base_lag_turns`] and follow-tangent
    /// as this run's base ([`choose_base_lag_turn`]), where the run has a base and a list;
    /// follow-tangent where its print cannot be scored.
    fn adopt_best_base(&mut self) -> Result<(), TrainError> {
        if !self.has_base() || self.cfg.base_lag_turns.is_empty() {
            return Ok(());
        }
        let (rivals, bases) = self.rivals_and_bases();
        let Some(rivals) = rivals else {
            return Ok(());
        };
        let listed: Vec<BasePrint> = bases
            .into_iter()
            .filter(|p| self.cfg.base_lag_turns.contains(&p.lag_turn))
            .collect();
        let lag_turn = choose_base_lag_turn(&listed, rivals.follow_tangent_composite_m);
        self.set_base_lag_turn(lag_turn)
    }

    /// Act on the base turning `lag_turn` of the lag: the residual task and refine's reference.
    fn set_base_lag_turn(&mut self, lag_turn: f64) -> Result<(), TrainError> {
        self.cfg.residual.lag_turn = lag_turn;
        self.reference = self.reference.clone().with_lag_turn(lag_turn);
        if let Task::Residual(task) = &mut self.task {
            task.set_lag_turn(lag_turn)?;
        }
        Ok(())
    }

    /// Act on the base on the steady lag where `steady` holds ([`ResidualConfig::steady_lag`]):
    /// the residual task and refine's reference.
    fn set_base_steady_lag(&mut self, steady: bool) -> Result<(), TrainError> {
        self.cfg.residual.steady_lag = steady;
        self.reference = self.reference.clone().with_steady_lag(steady);
        if let Task::Residual(task) = &mut self.task {
            task.set_steady_lag(steady)?;
        }
        Ok(())
    }

    /// This run's target printed by follow-lagged and follow-tangent
    /// ([`zero_shot_rivals`](Self::zero_shot_rivals)) and by the bases of
    /// [`ZERO_SHOT_LAG_TURNS`] and [`TrainConfig::base_lag_turns`] ([`print_bases`]), made
    /// once: the zero-shot choice and the run's own base both weigh them.
    fn rivals_and_bases(&mut self) -> (Option<ZeroShotRivals>, Vec<BasePrint>) {
        if self.rivals_and_bases.is_none() {
            let rivals = self.zero_shot_rivals();
            let mut turns = ZERO_SHOT_LAG_TURNS.to_vec();
            turns.extend(&self.cfg.base_lag_turns);
            turns.sort_by(f64::total_cmp);
            turns.dedup();
            let bases = if rivals.is_some() {
                print_bases(self.task.printing(), &turns)
            } else {
                Vec::new()
            };
            self.rivals_and_bases = Some((rivals, bases));
        }
        self.rivals_and_bases.clone().unwrap_or_default()
    }

    /// Follow-lagged's and follow-tangent's prints of this run's target, as
    /// [`choose_zero_shot_filter`] weighs them (`None` where either print cannot be scored:
    /// the zero-shot print is then the best composite). The two prints are kept for
    /// [`Trainer::finish`] where they could be scored.
    fn zero_shot_rivals(&mut self) -> Option<ZeroShotRivals> {
        let mut print = |baseline: Baseline| {
            let mut env = self.task.printing().clone();
            let episode_return = baselines::run(&mut env, baseline, self.cfg.follow_speed_m_s);
            self.baseline_prints.retain(|r| r.name != baseline.name());
            if let Ok(made) = rollout_of(&env, baseline.name(), episode_return) {
                self.baseline_prints.push(made);
            }
            env.scored()
        };
        let (lagged, _) = print(Baseline::FollowLagged);
        let (_, tangent_composite_m) = print(Baseline::FollowTangent);
        if !tangent_composite_m.is_finite() {
            return None;
        }
        Some(ZeroShotRivals {
            follow_lagged: lagged.ok()?,
            follow_tangent_composite_m: tangent_composite_m,
        })
    }

    /// The pretrained writer's zero-shot print, when the run has one (computed at the start).
    pub fn zero_shot(&self) -> Option<&Rollout> {
        self.zero_shot.as_ref()
    }

    /// What the run started from, and why.
    pub fn init(&self) -> &InitReport {
        &self.init
    }

    fn refine_pending(&self) -> bool {
        self.refine.as_ref().is_some_and(|r| !r.is_done())
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// V-RACER episodes trained.
    pub fn episodes_done(&self) -> usize {
        self.episodes_done
    }

    /// Steps run (refine's and V-RACER's), out of [`TrainConfig::total_steps`].
    pub fn steps_done(&self) -> usize {
        self.refine.as_ref().map_or(0, |r| r.steps_done())
            + if self.cfg.uses_vracer() {
                self.episodes_done
            } else {
                0
            }
    }

    /// Whether every step has run (`run_episode` itself never refuses more V-RACER episodes).
    pub fn is_done(&self) -> bool {
        !self.refine_pending()
            && (!self.cfg.uses_vracer() || self.episodes_done >= self.cfg.episodes)
    }

    /// The printing environment.
    pub fn env(&self) -> &PrintingEnv {
        self.task.printing()
    }

    /// The learner.
    pub fn learner(&self) -> &Vracer {
        &self.learner
    }

    /// Every report so far.
    pub fn reward_curve(&self) -> &[EpisodeReport] {
        &self.reward_curve
    }

    /// The refine state, when the run uses one.
    pub fn refine(&self) -> Option<&Refine> {
        self.refine.as_ref()
    }

    /// Deterministic whole print of the current policy.
    fn evaluate(&mut self) -> Result<Evaluation, TrainError> {
        if let Task::Residual(env) = &mut self.task {
            env.begin_evaluation();
        }
        let summary = evaluate_episode(self.task.environment(), &self.learner)?;
        let (metrics, composite_score_m) = self.task.printing().scored();
        Ok(Evaluation {
            episode_return: summary.episode_return,
            mean_deviation_m: metrics.map_or(f64::NAN, |m| m.mean_deviation_m),
            composite_score_m,
        })
    }

    /// The next step: a refine iteration while refine runs, else one V-RACER episode with its
    /// gradient steps and the evaluation when due.
    pub fn run_episode(&mut self) -> Result<EpisodeReport, TrainError> {
        if self.refine_pending() {
            return self.refine_step();
        }
        let started = Instant::now();
        if let Task::Residual(env) = &mut self.task {
            env.begin_training_episode(self.episodes_done as u64);
        }
        let episode = self.episodes_done;
        let stride = self.cfg.episodes.div_ceil(ACTION_DENSITY_EPISODES).max(1);
        let sampled = episode.is_multiple_of(stride) || episode + 1 == self.cfg.episodes;
        // Recording only stores the nozzle's pose after each step: it does not change the run.
        self.task.printing_mut().set_recording(sampled);
        let summary = if self.cfg.learner.collector_thread {
            train_episode_with_collector(self.task.environment(), &mut self.learner)?
        } else {
            train_episode(self.task.environment(), &mut self.learner)?
        };
        if sampled {
            let env = self.task.printing_mut();
            let counts = velocity_histogram(
                env.recording().map_or(&[], |r| r.nozzle.as_slice()),
                env.config().max_speed_m_s,
                ACTION_DENSITY_BINS,
            );
            env.set_recording(false);
            self.action_density
                .push(ActionDensityEpisode { episode, counts });
        }
        let printed_length_m = self.task.printing().printed_length_m();
        self.episodes_done += 1;
        // Every `eval_every` episodes, and always after the last, so the final policy is a
        // candidate too (`eval_every: 0` evaluates only then).
        let due = (self.cfg.eval_every > 0
            && self.episodes_done.is_multiple_of(self.cfg.eval_every))
            || self.episodes_done == self.cfg.episodes;
        let eval = if due {
            let eval = self.evaluate()?;
            if eval.composite_score_m < self.best_score_m {
                self.best_return = eval.episode_return;
                self.best_score_m = eval.composite_score_m;
                self.best_episode = Some(episode);
                self.best_params = self.learner.net().snapshot();
                self.best_norm = self.learner.normaliser().clone();
            }
            Some(eval)
        } else {
            None
        };
        let report = EpisodeReport {
            episode: self.reward_curve.len(),
            phase: vracer_phase(),
            episode_return: summary.episode_return,
            length_steps: summary.length_steps,
            printed_length_m,
            beta: self.learner.beta(),
            far_policy_fraction: self.learner.buffer().far_fraction(),
            sigma: self.learner.mean_sigma(),
            wall_time_s: started.elapsed().as_secs_f64(),
            eval_return: eval.as_ref().map(|e| e.episode_return),
            eval_mean_deviation_m: eval.as_ref().map(|e| e.mean_deviation_m),
            best_return: self.best_return,
            terminal: summary.end == EpisodeEnd::Terminal,
            grad_steps: self.learner.grad_steps(),
            eval_composite_score_m: eval.as_ref().map(|e| e.composite_score_m),
            best_composite_score_m: Some(self.best_score_m).filter(|s| s.is_finite()),
        };
        self.reward_curve.push(report.clone());
        Ok(report)
    }

    fn refine_step(&mut self) -> Result<EpisodeReport, TrainError> {
        let started = Instant::now();
        let refine = self.refine.as_mut().expect("refine pending");
        let env = self.task.printing_mut();
        env.set_recording(false);
        let best_before = refine.best_score_m();
        let step = refine
            .step(env, &self.reference)
            .expect("a pending refine has a step");
        let done = refine.is_done();
        let best_plan = refine.best_plan().clone();
        // On a new best plan the environment (and so the job page's live deposit, sent after
        // every "evaluation") should show its print: an ILC step has just printed it; a CMA-ES
        // generation scored its candidates on copies, so the best one is printed once more.
        let best_print = (step.best_score_m < best_before).then(|| {
            let episode_return = match step.phase {
                RefinePhase::Ilc => step.episode_return,
                RefinePhase::CmaEs => run_plan(env, &self.reference, &best_plan).episode_return,
            };
            let mean_deviation_m = env.metrics().map_or(f64::NAN, |m| m.mean_deviation_m);
            (episode_return, mean_deviation_m)
        });
        let printed_length_m = env.printed_length_m();
        let length_steps = env.steps();
        if done {
            // Refine has given the residual's base: the untrained policy (= that plan, exactly)
            // is the first candidate.
            if let Task::Residual(env) = &mut self.task {
                env.set_plan(best_plan);
            }
            if self.cfg.uses_vracer() {
                let eval = self.evaluate()?;
                self.best_return = eval.episode_return;
                self.best_score_m = eval.composite_score_m;
                self.best_params = self.learner.net().snapshot();
                self.best_norm = self.learner.normaliser().clone();
            }
        }
        let report = EpisodeReport {
            episode: self.reward_curve.len(),
            phase: match step.phase {
                RefinePhase::Ilc => "ilc".into(),
                RefinePhase::CmaEs => "cma-es".into(),
            },
            episode_return: step.episode_return,
            length_steps,
            printed_length_m,
            beta: self.learner.beta(),
            far_policy_fraction: 0.0,
            sigma: 0.0,
            wall_time_s: started.elapsed().as_secs_f64(),
            eval_return: best_print.map(|(ret, _)| ret),
            eval_mean_deviation_m: best_print.map(|(_, dev)| dev),
            best_return: self.best_return,
            terminal: false,
            grad_steps: self.learner.grad_steps(),
            eval_composite_score_m: Some(step.score_m).filter(|s| s.is_finite()),
            best_composite_score_m: Some(step.best_score_m).filter(|s| s.is_finite()),
        };
        self.reward_curve.push(report.clone());
        Ok(report)
    }

    /// Roll out the kept policy (deterministic) and every baseline, with metrics, and name the
    /// delivered controller.
    pub fn finish(&mut self) -> Result<TrainOutcome, TrainError> {
        let refine_plan = self.refine.as_ref().map(|r| r.best_plan().clone());
        let policy = match (self.cfg.algorithm, &refine_plan) {
            (Algorithm::Refine, Some(plan)) => {
                let env = self.task.printing_mut();
                env.set_recording(true);
                let ret = run_plan(env, &self.reference, plan).episode_return;
                self.rollout("policy", ret)?
            }
            _ => {
                let current = self.learner.net().snapshot();
                let current_norm = self.learner.normaliser().clone();
                self.learner.net_mut().load(&self.best_params)?;
                self.learner.set_normaliser(self.best_norm.clone());
                let prints = self.print_kept_policy();
                self.learner.net_mut().load(&current)?;
                self.learner.set_normaliser(current_norm);
                let (policy, mirror_averaged) = prints?;
                self.policy_mirror_averaged = mirror_averaged;
                policy
            }
        };
        let mut baselines = Vec::new();
        for b in Baseline::ALL {
            if let Some(made) = self.baseline_prints.iter().find(|r| r.name == b.name()) {
                baselines.push(made.clone());
                continue;
            }
            let ret = baselines::run(self.task.printing_mut(), b, self.cfg.follow_speed_m_s);
            baselines.push(self.rollout(b.name(), ret)?);
        }
        if self.cfg.algorithm == Algorithm::Vracer
            && let Some(plan) = &refine_plan
        {
            let env = self.task.printing_mut();
            env.set_recording(true);
            let ret = run_plan(env, &self.reference, plan).episode_return;
            baselines.push(self.rollout("refine", ret)?);
        }
        if let Some(zero_shot) = &self.zero_shot {
            baselines.push(zero_shot.clone());
        }
        self.task.printing_mut().set_recording(false);
        let delivered = deliver_run(&policy, &baselines, self.episodes_done > 0);
        let delivered_nozzle = std::iter::once(&policy)
            .chain(&baselines)
            .find(|r| r.name == delivered.controller)
            .unwrap_or(&policy)
            .nozzle
            .clone();
        let noise_robustness = Some(printing::robustness::noise_study(
            self.task.printing_mut(),
            &printing::robustness::commands_of(&delivered_nozzle),
            NOISE_RUNS,
            NOISE_RELATIVE,
            self.cfg.seed,
        ));
        Ok(TrainOutcome {
            policy,
            baselines,
            algorithm: self.cfg.algorithm,
            delivered,
            reward_curve: self.reward_curve.clone(),
            target: self.task.printing().target().clone(),
            target_heading_rad: printing::start_heading_rad(&self.cfg.env.target),
            episodes_done: self.episodes_done,
            lead_in: *self.task.printing().lead_in(),
            best_episode: self.best_episode,
            noise_robustness,
            action_density: (!self.action_density.is_empty()).then(|| ActionDensity {
                bins: ACTION_DENSITY_BINS,
                max_speed_m_s: self.task.printing().config().max_speed_m_s,
                episodes: self.action_density.clone(),
            }),
            init: Some(self.init.clone()),
            policy_mirror_averaged: self.policy_mirror_averaged,
        })
    }

    fn rollout(&self, name: &str, episode_return: f64) -> Result<Rollout, TrainError> {
        rollout_of(self.task.printing(), name, episode_return)
    }

    /// The learner's policy (the kept one, loaded) printing the whole target, and on the
    /// residual task with the contact observation also averaged with its mirror image
    /// ([`ZeroShotFilter::mirror_averaged`]): the better print by composite score (a tie: the
    /// policy as it is), and whether it is the averaged one. A policy learns a handedness
    /// the physics does not have, the writer's or its own; the averaged one has none.
    fn print_kept_policy(&mut self) -> Result<(Rollout, bool), TrainError> {
        let mirror = match &self.task {
            Task::Residual(env) => env.contact_mirror().map(|m| (m, env.obs_dim())),
            Task::Absolute(_) => None,
        };
        let frames = self.learner.input_frames();
        let print = |trainer: &mut Self, mirror_averaged: bool| {
            trainer.task.printing_mut().set_recording(true);
            if let Task::Residual(env) = &mut trainer.task {
                env.begin_evaluation();
            }
            let learner = &trainer.learner;
            let summary = evaluate_acting(
                trainer.task.environment(),
                |h| learner.act_deterministic(h),
                mirror.filter(|_| mirror_averaged),
                frames,
            )?;
            trainer.rollout("policy", summary.episode_return)
        };
        let plain = print(self, false)?;
        if mirror.is_none() || !self.cfg.mirror_averaged_policy {
            return Ok((plain, false));
        }
        let averaged = print(self, true)?;
        Ok(
            if averaged.metrics.composite_score_m < plain.metrics.composite_score_m {
                (averaged, true)
            } else {
                (plain, false)
            },
        )
    }

    /// Write a checkpoint into `dir` atomically (a sibling temporary directory renamed over it).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let tmp = sibling(dir, "tmp");
        let old = sibling(dir, "old");
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| TrainError::checkpoint(&tmp, e))?;
        self.learner.save(&tmp)?;
        let state = TrainerState {
            config: self.cfg.clone(),
            episodes_done: self.episodes_done,
            reward_curve: self.reward_curve.clone(),
            best_return: self.best_return,
            best_episode: self.best_episode,
            best_score_m: self.best_score_m,
            refine: self.refine.clone(),
            best_norm: Some(self.best_norm.clone()),
            action_density: self.action_density.clone(),
            policy_start: Some(self.policy_start.clone()),
        };
        let path = tmp.join(TRAINER_STATE);
        let json = serde_json::to_vec(&state).map_err(|e| TrainError::checkpoint(&path, e))?;
        std::fs::write(&path, json).map_err(|e| TrainError::checkpoint(&path, e))?;
        save_kept_policy(&tmp, self.learner.net().names(), &self.best_params)?;
        if dir.exists() {
            let _ = std::fs::remove_dir_all(&old);
            std::fs::rename(dir, &old).map_err(|e| TrainError::checkpoint(dir, e))?;
        }
        std::fs::rename(&tmp, dir).map_err(|e| TrainError::checkpoint(dir, e))?;
        let _ = std::fs::remove_dir_all(&old);
        Ok(())
    }

    /// Resume from a checkpoint. `cfg` must match the checkpoint's except `episodes`,
    /// `eval_every` and `torch_threads`; the stabilisation is rerun (it is deterministic).
    pub fn load_checkpoint(cfg: TrainConfig, dir: &Path) -> Result<Self, TrainError> {
        Self::load_checkpoint_with_pretrained(cfg, dir, None)
    }

    /// [`load_checkpoint`](Self::load_checkpoint) for a run that was started
    /// [`with_pretrained`](Self::with_pretrained): the zero-shot path is rolled out again (it is
    /// deterministic); the network is the checkpoint's.
    pub fn load_checkpoint_with_pretrained(
        cfg: TrainConfig,
        dir: &Path,
        pretrained: Option<&Pretrained>,
    ) -> Result<Self, TrainError> {
        cfg.validate()?;
        let path = dir.join(TRAINER_STATE);
        let bytes = std::fs::read(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let state: TrainerState =
            serde_json::from_slice(&bytes).map_err(|e| TrainError::checkpoint(&path, e))?;
        // A policy started from the writer acts through the dead band and smoothing of its
        // best-composite print (chosen deterministically, so the same ones again); the
        // checkpoint has them.
        let mut cfg = cfg;
        if pretrained.is_some() && cfg.init == InitKind::Pretrained {
            cfg.residual.deadband = state.config.residual.deadband;
            cfg.residual.smoothing = state.config.residual.smoothing;
            cfg.residual.lag_turn = state.config.residual.lag_turn;
            cfg.residual.steady_lag = state.config.residual.steady_lag;
        }
        // The run's own base was chosen from its base prints, deterministically: the same one
        // again, which the checkpoint has. A checkpoint written before runs chose their base
        // goes on on the base it had.
        if !cfg.base_lag_turns.is_empty() {
            cfg.residual.lag_turn = state.config.residual.lag_turn;
            if state.config.base_lag_turns.is_empty() {
                cfg.base_lag_turns.clear();
            }
        }
        let mut comparable = cfg.clone();
        comparable.episodes = state.config.episodes;
        comparable.eval_every = state.config.eval_every;
        comparable.torch_threads = state.config.torch_threads;
        if comparable != state.config {
            let saved = &state.config;
            let field = [
                ("env", saved.env == cfg.env),
                ("learner", saved.learner == cfg.learner),
                ("network", saved.network == cfg.network),
                ("seed", saved.seed == cfg.seed),
                (
                    "follow_speed_m_s",
                    saved.follow_speed_m_s == cfg.follow_speed_m_s,
                ),
                ("algorithm", saved.algorithm == cfg.algorithm),
                ("action", saved.action == cfg.action),
                ("base", saved.base == cfg.base),
                ("refine", saved.refine == cfg.refine),
                ("residual", saved.residual == cfg.residual),
                ("init", saved.init == cfg.init),
                ("base_lag_turns", saved.base_lag_turns == cfg.base_lag_turns),
            ]
            .into_iter()
            .find(|(_, same)| !same)
            .map_or("the configuration", |(f, _)| f);
            return Err(TrainError::checkpoint(
                dir,
                format!("`{field}` differs from the checkpoint's"),
            ));
        }
        let mut trainer = Self::build(cfg)?;
        let learner = Vracer::load(dir)?;
        if learner.net().shape().obs_dim != trainer.task.environment().obs_dim() {
            return Err(TrainError::checkpoint(dir, "observation dimension differs"));
        }
        let best_params = load_kept_policy(dir, learner.net().names())?;
        if let Some(refine) = &state.refine
            && refine.is_done()
            && let Task::Residual(env) = &mut trainer.task
        {
            env.set_plan(refine.best_plan().clone());
        }
        trainer.best_norm = state
            .best_norm
            .unwrap_or_else(|| learner.normaliser().clone());
        trainer.learner = learner;
        trainer.best_params = best_params;
        trainer.episodes_done = state.episodes_done;
        trainer.reward_curve = state.reward_curve;
        trainer.best_return = state.best_return;
        trainer.best_episode = state.best_episode;
        trainer.best_score_m = state.best_score_m;
        trainer.action_density = state.action_density;
        if trainer.cfg.uses_refine() {
            trainer.refine = state.refine;
        }
        // (a resumed run sent its first result before)
        trainer.attach_pretrained(pretrained, Some(state.policy_start.as_ref()), &mut |_| {})?;
        trainer.policy_start = state
            .policy_start
            .unwrap_or_else(|| trainer.init.policy_start());
        trainer.init.base_lag_turn = trainer.has_base().then_some(trainer.cfg.residual.lag_turn);
        Ok(trainer)
    }
}

/// Write the kept policy's tensors into checkpoint `dir`, named like the network's parameters.
pub(crate) fn save_kept_policy(
    dir: &Path,
    names: &[String],
    params: &[Tensor],
) -> Result<(), TrainError> {
    let named: Vec<(String, Tensor)> = names
        .iter()
        .cloned()
        .zip(params.iter().map(|t| t.shallow_clone()))
        .collect();
    let path = dir.join(BEST_POLICY);
    Tensor::save_multi(&named, &path).map_err(|e| TrainError::checkpoint(&path, e))
}

/// Read the kept policy's tensors from checkpoint `dir`, in the order of `names`.
pub(crate) fn load_kept_policy(dir: &Path, names: &[String]) -> Result<Vec<Tensor>, TrainError> {
    let path = dir.join(BEST_POLICY);
    let tensors = Tensor::load_multi(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
    let map: std::collections::HashMap<String, Tensor> = tensors.into_iter().collect();
    names
        .iter()
        .map(|n| {
            map.get(n)
                .map(|t| t.shallow_clone())
                .ok_or_else(|| TrainError::checkpoint(&path, format!("missing tensor {n}")))
        })
        .collect()
}

/// A recorded run of `env`'s last episode, with its metrics.
fn rollout_of(env: &PrintingEnv, name: &str, episode_return: f64) -> Result<Rollout, TrainError> {
    let print_time_s = env.episode_time_s();
    let metrics = env.metrics().map_err(|e| PrintingError::Pattern {
        during: format!("metrics of {name}"),
        message: e.to_string(),
    })?;
    Ok(Rollout {
        name: name.to_string(),
        deposited: env.deposited_since_snapshot(),
        nozzle: env
            .recording()
            .map(|r| r.nozzle.clone())
            .unwrap_or_default(),
        metrics,
        print_time_s,
        episode_return,
    })
}

/// The controller with the lowest composite score; ties go to the earlier one (the policy
/// first), and a run that could not be scored never wins.
pub fn deliver<'a>(rollouts: impl IntoIterator<Item = &'a Rollout>) -> Delivered {
    let mut best: Option<Delivered> = None;
    for r in rollouts {
        let score = r.metrics.composite_score_m;
        let better = match &best {
            None => true,
            Some(b) => score < b.composite_score_m,
        };
        if better {
            best = Some(Delivered {
                controller: r.name.clone(),
                composite_score_m: score,
            });
        }
    }
    best.unwrap_or_else(delivered_policy)
}

/// What a run delivers ([`deliver`]) of its `policy` and `baselines`: ties go to the policy,
/// except in a run that `trained` no episode, where the zero-shot path (`pretrained`) comes
/// first: that run's policy is the untrained writer, and a user who asked for the zero-shot
/// path alone (`episodes: 0`) gets it named as such.
pub fn deliver_run(policy: &Rollout, baselines: &[Rollout], trained: bool) -> Delivered {
    let mut candidates: Vec<&Rollout> = std::iter::once(policy).chain(baselines).collect();
    if !trained && let Some(at) = candidates.iter().position(|r| r.name == "pretrained") {
        let zero_shot = candidates.remove(at);
        candidates.insert(0, zero_shot);
    }
    deliver(candidates)
}

fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    dir.with_file_name(format!(".{name}.{suffix}"))
}
