//! The target-conditioned generalist: one residual policy on `follow-tangent`, trained across
//! the seeded curve distribution ([`printing::curves`]) at several heights, that then writes a
//! target it has never seen (zero-shot) and is fine-tuned per job.
//!
//! - [`CurveSetEnv`]: many residual tasks (one per curve and height, each on its own stabilised
//!   thread) behind one [`Environment`]. Actions are in [−1, 1] and scaled by the chosen task's
//!   own bounds (they depend on the laying speed, so on the height); the residual task's own
//!   observation already measures lengths in lags and its last action in bounds, and carries the
//!   height, so one network reads every task the same way.
//! - [`Pretrainer`]: V-RACER episodes over the training curves (two-second windows and whole
//!   prints of a task picked by a seeded hash of the episode), a deterministic evaluation on the
//!   validation curves every `eval_every` episodes scored as the mean of policy / base composite
//!   scores, keeping the best (the untrained, zero-mean policy — follow-tangent exactly — scores
//!   1 and is the first candidate); checkpoints and exact resume.
//! - Before V-RACER, [`Pretrainer::run_hindsight`] (when `hindsight.prints_per_task` > 0):
//!   noisy prints of every training task (the base plus smooth noise in the first round, the
//!   regressed policy plus noise after), each relabelled as its own target
//!   ([`printing::hindsight`]), and a regression of the policy's mean on the pairs gathered so
//!   far (every round's), under a normalisation fitted to them that the learner then keeps
//!   ([`Vracer::adopt_normaliser`]). Each round is validated like an episode report.
//! - The pretrained weights themselves (their files, manifest, checksum and fit checks) are
//!   [`crate::pretrained`].

use crate::adam::Adam;
use crate::env::{
    Environment, Step, evaluate_episode, train_episode, train_episode_with_collector,
};
use crate::learner::Vracer;
use crate::net::{NetInput, NetworkKind, PolicyNet};
use crate::norm::Normaliser;
use crate::pretrained::Pretrained;
use crate::{TrainError, VracerConfig};
use printing::curves::{CurveFamily, SampledCurve, sample_curve_of};
use printing::hindsight::{RelabelSettings, noisy_print, relabel};
use printing::reference::Plan;
use printing::residual::{ResidualConfig, ResidualEnv};
use printing::{EnvConfig, PrintingEnv, PrintingError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;
use tch::{Kind, Tensor};

/// One task of a curve set: which curve at which height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveTask {
    /// The curve's name.
    pub name: String,
    /// Nozzle height, m.
    pub height_m: f64,
    /// The curve's length, m.
    pub length_m: f64,
}

/// Many residual tasks behind one environment, with actions in [−1, 1].
pub struct CurveSetEnv {
    tasks: Vec<ResidualEnv>,
    info: Vec<CurveTask>,
    training: Vec<usize>,
    seed: u64,
    current: usize,
}

/// Control steps an episode of `length_m` may last: 3 × its length at 2 mm/s (the worker's cap).
pub fn max_steps_for(length_m: f64, control_period_s: f64) -> usize {
    (3.0 * length_m / 0.002 / control_period_s).ceil() as usize
}

impl CurveSetEnv {
    /// Residual tasks (on `follow-tangent`) for `curves`, each `(index into threads, curve)`, on
    /// the stabilised `threads`; `training` lists the tasks training episodes draw from.
    pub fn new(
        threads: &[PrintingEnv],
        curves: &[(usize, SampledCurve)],
        training: Vec<usize>,
        residual: &ResidualConfig,
        seed: u64,
    ) -> Result<Self, TrainError> {
        let mut tasks = Vec::with_capacity(curves.len());
        let mut info = Vec::with_capacity(curves.len());
        for (i, (thread, curve)) in curves.iter().enumerate() {
            let base = &threads[*thread];
            let max_steps = max_steps_for(curve.curve.length_m(), base.config().control_period_s);
            let env = base.with_target(curve.curve.clone(), max_steps);
            info.push(CurveTask {
                name: curve.name.clone(),
                height_m: env.config().height_m,
                length_m: curve.curve.length_m(),
            });
            tasks.push(ResidualEnv::new(
                env,
                residual.clone(),
                Plan::default(),
                seed ^ (i as u64).wrapping_mul(0x2545_f491_4f6c_dd1d),
            )?);
        }
        if tasks.is_empty() {
            return Err(TrainError::config("curves", "no task in the curve set"));
        }
        let dim = tasks[0].obs_dim();
        if tasks.iter().any(|t| t.obs_dim() != dim) {
            return Err(TrainError::config(
                "curves",
                "the tasks' observations differ in size (mixed degrees of freedom?)",
            ));
        }
        if training.iter().any(|&t| t >= tasks.len()) {
            return Err(TrainError::config(
                "curves",
                "a training index is out of range",
            ));
        }
        Ok(CurveSetEnv {
            tasks,
            info,
            training,
            seed,
            current: 0,
        })
    }

    /// The tasks.
    pub fn tasks(&self) -> &[CurveTask] {
        &self.info
    }

    /// The residual task `index`.
    pub fn task(&self, index: usize) -> &ResidualEnv {
        &self.tasks[index]
    }

    /// The next reset starts training episode `episode` on a training task chosen by a seeded
    /// hash of the episode.
    pub fn begin_training_episode(&mut self, episode: u64) {
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.seed ^ episode.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        rng.set_stream(7);
        self.current = self.training[rng.random_range(0..self.training.len())];
        self.tasks[self.current].begin_training_episode(episode);
    }

    /// The next reset starts the whole print of task `index`.
    pub fn begin_evaluation(&mut self, index: usize) {
        self.current = index;
        self.tasks[index].begin_evaluation();
    }

    /// The printing environment of the current task (its last print).
    pub fn printing(&self) -> &PrintingEnv {
        self.tasks[self.current].inner()
    }

    /// Every task acts through `deadband` from now on.
    pub fn set_deadband(&mut self, deadband: f64) -> Result<(), TrainError> {
        for task in &mut self.tasks {
            task.set_deadband(deadband)?;
        }
        Ok(())
    }
}

/// Scale actions in [−1, 1] to `bounds` (symmetric about 0 for the residual task).
fn scale_action(action: &[f64], bounds: &[(f64, f64)]) -> Vec<f64> {
    action
        .iter()
        .zip(bounds)
        .map(|(a, (lo, hi))| lo + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo))
        .collect()
}

impl Environment for CurveSetEnv {
    fn obs_dim(&self) -> usize {
        self.tasks[0].obs_dim()
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-1.0, 1.0); self.tasks[0].action_bounds().len()]
    }

    fn reset(&mut self) -> Result<Vec<f64>, PrintingError> {
        self.tasks[self.current].reset()
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, PrintingError> {
        let task = &mut self.tasks[self.current];
        let scaled = scale_action(action, &task.action_bounds());
        task.step(&scaled)
    }
}

/// Hindsight-relabelled regression before V-RACER (see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HindsightConfig {
    /// Noisy prints of each training task per round (0: no regression, V-RACER from the zero
    /// residual).
    pub prints_per_task: usize,
    /// Rounds: the first prints with the base plus noise, later ones with the policy regressed
    /// so far plus noise, and every round regresses on all the pairs gathered.
    pub rounds: usize,
    /// Passes over the pairs per round.
    pub epochs: usize,
    /// Pairs per gradient step.
    pub batch_size: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// The noise on each action, in units of its bound.
    pub noise_std: f64,
    /// The noise's correlation time, s.
    pub noise_correlation_s: f64,
    /// A relabelled print whose replay lays it worse than this many lags (mean deviation) is
    /// dropped.
    pub max_deviation_lags: f64,
    /// Gains tried on the regressed residual (its mean head scaled by each); the one the
    /// validation curves score best is kept. A cloned policy meets states its demonstrations
    /// never had (its contact off the target: a print is always on itself), and a smaller
    /// residual drifts less there.
    pub gains: Vec<f64>,
}

impl Default for HindsightConfig {
    fn default() -> Self {
        HindsightConfig {
            prints_per_task: 0,
            rounds: 1,
            epochs: 40,
            batch_size: 256,
            learning_rate: 1e-3,
            noise_std: 0.25,
            noise_correlation_s: 1.0,
            max_deviation_lags: 0.1,
            gains: vec![1.0, 0.75, 0.5],
        }
    }
}

impl HindsightConfig {
    fn validate(&self) -> Result<(), TrainError> {
        if self.prints_per_task == 0 {
            return Ok(());
        }
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(TrainError::config(field, format!("must be > 0, got {v}")))
            }
        };
        positive("hindsight.learning_rate", self.learning_rate)?;
        positive("hindsight.noise_correlation_s", self.noise_correlation_s)?;
        positive("hindsight.max_deviation_lags", self.max_deviation_lags)?;
        if self.gains.is_empty() {
            return Err(TrainError::config(
                "hindsight.gains",
                "give at least one gain",
            ));
        }
        for &g in &self.gains {
            positive("hindsight.gains", g)?;
        }
        if !(self.noise_std.is_finite() && (0.0..=1.0).contains(&self.noise_std)) {
            return Err(TrainError::config(
                "hindsight.noise_std",
                format!(
                    "must be in [0, 1] (units of the bound), got {}",
                    self.noise_std
                ),
            ));
        }
        for (field, v) in [
            ("hindsight.rounds", self.rounds),
            ("hindsight.epochs", self.epochs),
            ("hindsight.batch_size", self.batch_size),
        ] {
            if v == 0 {
                return Err(TrainError::config(field, "must be >= 1"));
            }
        }
        Ok(())
    }
}

/// Settings of a pretraining run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainConfig {
    /// Seed of the training curves (`seed`), the validation curves (`seed + 1`) and the learner.
    pub seed: u64,
    /// Heights trained at, m.
    pub heights_m: Vec<f64>,
    /// Training curves at each height.
    pub curves_per_height: usize,
    /// Validation curves at each height (they choose the kept policy).
    pub validation_per_height: usize,
    /// The curve families drawn, cycled in this order (empty: every family).
    #[serde(default)]
    pub families: Vec<CurveFamily>,
    /// V-RACER episodes.
    pub episodes: usize,
    /// Validation every this many episodes.
    pub eval_every: usize,
    /// The environment every task starts from (fluid, nozzle, speeds); its target and height
    /// are replaced per task.
    pub env: EnvConfig,
    /// The learner.
    pub learner: VracerConfig,
    /// The residual task.
    pub residual: ResidualConfig,
    /// The hindsight regression before V-RACER (settings from before it: off).
    #[serde(default)]
    pub hindsight: HindsightConfig,
    /// Dead bands ([`ResidualConfig::deadband`]) tried on the kept policy once training is
    /// over, on the validation curves; the best is the writer's (its manifest's
    /// `residual.deadband`). Empty: none tried, the residual's own is kept.
    #[serde(default)]
    pub deadbands: Vec<f64>,
}

impl PretrainConfig {
    /// The defaults the shipped weights were trained with, on `env` (a default job's
    /// environment): heights 2–10 cm, 12 training and 6 validation curves at each (two and one of each family), the curvature term on, the job's
    /// learner on the follow-tangent base (one gradient step a decision, the collector on its
    /// own thread).
    pub fn defaults(env: EnvConfig, seed: u64) -> PretrainConfig {
        let job = crate::TrainConfig::job_default(env, seed);
        PretrainConfig {
            seed,
            heights_m: vec![0.02, 0.035, 0.05, 0.065, 0.08, 0.10],
            curves_per_height: 12,
            validation_per_height: 6,
            families: CurveFamily::ALL.to_vec(),
            episodes: 5000,
            eval_every: 50,
            env: job.env,
            learner: VracerConfig {
                grad_steps_per_env_step: 1.0,
                collector_thread: true,
                ..job.learner
            },
            residual: ResidualConfig {
                curvature_weight: 1.0,
                ..job.residual
            },
            hindsight: HindsightConfig::default(),
            deadbands: Vec::new(),
        }
    }

    /// Check the ranges.
    pub fn validate(&self) -> Result<(), TrainError> {
        if self.heights_m.is_empty() {
            return Err(TrainError::config("heights_m", "give at least one height"));
        }
        for h in &self.heights_m {
            if !(h.is_finite() && (self.env.min_height_m..=self.env.max_height_m).contains(h)) {
                return Err(TrainError::config(
                    "heights_m",
                    format!(
                        "{h} m is outside the nozzle's range [{}, {}] m",
                        self.env.min_height_m, self.env.max_height_m
                    ),
                ));
            }
        }
        if self.curves_per_height == 0 {
            return Err(TrainError::config("curves_per_height", "must be >= 1"));
        }
        if self.validation_per_height == 0 {
            return Err(TrainError::config("validation_per_height", "must be >= 1"));
        }
        if self.eval_every == 0 {
            return Err(TrainError::config("eval_every", "must be >= 1"));
        }
        self.env.validate()?;
        self.learner.validate()?;
        self.residual.validate()?;
        self.hindsight.validate()?;
        for &d in &self.deadbands {
            if !(d.is_finite() && (0.0..1.0).contains(&d)) {
                return Err(TrainError::config(
                    "deadbands",
                    format!("each must be in [0, 1) (a fraction of each bound), got {d}"),
                ));
            }
        }
        Ok(())
    }
}

/// The bound on the curves' turning radius at a height: twice the still coil's radius there
/// (the lag length when the coil could not be measured), so a curve's tightest turn stays a
/// printable one.
pub fn min_turn_radius_m(thread: &PrintingEnv) -> f64 {
    let lag = thread.lead_in().lag_m;
    thread
        .still_coil()
        .map(|c| 2.0 * c.radius_m)
        .filter(|r| r.is_finite() && *r > 0.0)
        .unwrap_or(lag[0].hypot(lag[1]))
        .max(1e-3)
}

/// The stabilised thread at each height (`env`'s target replaced by a 5 cm line).
pub fn stabilise_heights(
    env: &EnvConfig,
    heights_m: &[f64],
) -> Result<Vec<PrintingEnv>, TrainError> {
    heights_m
        .iter()
        .map(|&h| {
            let mut cfg = env.clone();
            cfg.height_m = h;
            cfg.target = pattern::Polyline::new(vec![[0.0, 0.0], [0.05, 0.0]])
                .expect("a line has two points");
            cfg.max_steps = max_steps_for(0.05, cfg.control_period_s);
            Ok(PrintingEnv::new(cfg)?)
        })
        .collect()
}

/// `per_height` curves of distribution `seed` at each of `threads`' heights, as
/// `(thread index, curve)`; curve indices run on across heights so every height sees every
/// family.
pub fn curves_at_heights(
    threads: &[PrintingEnv],
    families: &[CurveFamily],
    seed: u64,
    per_height: usize,
) -> Vec<(usize, SampledCurve)> {
    let mut out = Vec::new();
    for (t, thread) in threads.iter().enumerate() {
        let r = min_turn_radius_m(thread);
        for k in 0..per_height {
            let index = (t * per_height + k) as u64;
            out.push((t, sample_curve_of(families, seed, index, r)));
        }
    }
    out
}

/// One validation of a pretraining run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainReport {
    /// Episodes trained when it ran.
    pub episode: usize,
    /// Mean over the validation tasks of policy / base composite score (1 = the base).
    pub validation_ratio: f64,
    /// The best so far.
    pub best_ratio: f64,
    /// Wall time of the episodes since the last report and this validation, s.
    pub wall_time_s: f64,
    /// The hindsight round this validation followed (`None`: an episode report).
    #[serde(default)]
    pub hindsight_round: Option<usize>,
    /// Relabelled demonstrations regressed on so far (hindsight reports).
    #[serde(default)]
    pub demonstrations: usize,
    /// The regression's mean squared error over its last pass, in squared units of the
    /// bounds (hindsight reports).
    #[serde(default)]
    pub regression_loss: Option<f64>,
    /// The gain kept on the regressed residual (hindsight reports).
    #[serde(default)]
    pub gain: Option<f64>,
    /// The dead band the kept policy was validated with (the dead-band reports after
    /// training).
    #[serde(default)]
    pub deadband: Option<f64>,
}

/// The writer a run started from ([`Pretrainer::start_from`]); the checkpoint keeps it, so a
/// resumed run records the writer it really started from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartingWriter {
    /// Where it was loaded from ([`Pretrained::source`]), as the command line named it.
    pub source: String,
    /// Its weights' SHA-256.
    pub weights_sha256: String,
    /// The heights its manifest lets jobs use it at, m.
    pub height_range_m: [f64; 2],
}

#[derive(Serialize, Deserialize)]
struct PretrainState {
    config: PretrainConfig,
    episodes_done: usize,
    reports: Vec<PretrainReport>,
    best_ratio: f64,
    best_episode: Option<usize>,
    best_norm: Normaliser,
    base_scores_m: Vec<f64>,
    #[serde(default)]
    hindsight_done: bool,
    #[serde(default)]
    started_from: Option<StartingWriter>,
}

const PRETRAIN_STATE: &str = "pretrain_state.json";

/// A pretraining run.
pub struct Pretrainer {
    cfg: PretrainConfig,
    env: CurveSetEnv,
    validation: Vec<usize>,
    base_scores_m: Vec<f64>,
    learner: Vracer,
    episodes_done: usize,
    reports: Vec<PretrainReport>,
    best_ratio: f64,
    best_episode: Option<usize>,
    best_params: Vec<Tensor>,
    best_norm: Normaliser,
    since_report: Instant,
    hindsight_done: bool,
    started_from: Option<StartingWriter>,
}

impl Pretrainer {
    /// Stabilise every height, draw the curves, record every task's base roll-out and score the
    /// base on the validation tasks.
    pub fn new(cfg: PretrainConfig) -> Result<Self, TrainError> {
        cfg.validate()?;
        tch::manual_seed(cfg.seed as i64);
        let threads = stabilise_heights(&cfg.env, &cfg.heights_m)?;
        let mut curves =
            curves_at_heights(&threads, &cfg.families, cfg.seed, cfg.curves_per_height);
        let training: Vec<usize> = (0..curves.len()).collect();
        curves.extend(curves_at_heights(
            &threads,
            &cfg.families,
            cfg.seed.wrapping_add(1),
            cfg.validation_per_height,
        ));
        let validation: Vec<usize> = (training.len()..curves.len()).collect();
        let env = CurveSetEnv::new(&threads, &curves, training, &cfg.residual, cfg.seed)?;
        let base_scores_m = validation
            .iter()
            .map(|&i| {
                let task = &env.tasks[i];
                let mut copy = task.inner().clone();
                printing::reference::run_plan(&mut copy, task.reference(), &Plan::default());
                copy.composite_score_m()
            })
            .collect();
        let learner = Vracer::new(
            cfg.learner.clone(),
            NetworkKind::Mlp,
            env.obs_dim(),
            &env.action_bounds(),
            cfg.seed,
        )?;
        Ok(Pretrainer {
            best_params: learner.net().snapshot(),
            best_norm: learner.normaliser().clone(),
            cfg,
            env,
            validation,
            base_scores_m,
            learner,
            episodes_done: 0,
            reports: Vec::new(),
            best_ratio: 1.0,
            best_episode: None,
            since_report: Instant::now(),
            hindsight_done: false,
            started_from: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PretrainConfig {
        &self.cfg
    }

    /// The curve set.
    pub fn env(&self) -> &CurveSetEnv {
        &self.env
    }

    /// Episodes trained.
    pub fn episodes_done(&self) -> usize {
        self.episodes_done
    }

    /// Whether every episode has run.
    pub fn is_done(&self) -> bool {
        self.episodes_done >= self.cfg.episodes
    }

    /// Every validation so far.
    pub fn reports(&self) -> &[PretrainReport] {
        &self.reports
    }

    /// The kept policy's validation ratio (1 = the base).
    pub fn best_ratio(&self) -> f64 {
        self.best_ratio
    }

    /// The learner.
    pub fn learner(&self) -> &Vracer {
        &self.learner
    }

    /// The validation tasks' indices in [`env`](Self::env) and the base's composite scores on
    /// them, m.
    pub fn validation(&self) -> (&[usize], &[f64]) {
        (&self.validation, &self.base_scores_m)
    }

    /// Mean policy / base composite score over the validation tasks, current policy.
    pub fn validate(&mut self) -> Result<f64, TrainError> {
        let mut sum = 0.0;
        for (k, &i) in self.validation.iter().enumerate() {
            self.env.begin_evaluation(i);
            evaluate_episode(&mut self.env, &self.learner)?;
            let score = self.env.printing().composite_score_m();
            // an unscorable print counts as 3 × the base
            sum += (score / self.base_scores_m[k].max(1e-9)).min(3.0);
        }
        Ok(sum / self.validation.len() as f64)
    }

    /// Start from `weights` (an earlier writer) instead of the untrained policy: its network,
    /// its σ and its observation normalisation (kept when learning starts, as the weights were
    /// fitted under it), validated at once and kept if it beats the base, so that a run from
    /// a writer never keeps a policy worse than it. Only before the first episode and the
    /// hindsight regression; the weights must act on this run's degrees of freedom, residual
    /// settings and network. One report, at episode 0.
    pub fn start_from(&mut self, weights: &Pretrained) -> Result<PretrainReport, TrainError> {
        let refuse = |reason: String| Err(TrainError::config("init", reason));
        if self.episodes_done > 0 || !self.reports.is_empty() {
            return refuse("a run starts from other weights before its first episode".into());
        }
        if self.hindsight_pending() {
            return refuse(
                "the hindsight regression would replace the weights' policy: use one or the other"
                    .into(),
            );
        }
        let m = weights.manifest();
        if m.dof != self.cfg.env.dof {
            return refuse(format!(
                "{} moves {:?}; this run's degrees of freedom are {:?}",
                weights.source(),
                m.dof,
                self.cfg.env.dof
            ));
        }
        if &m.network != self.learner.net().shape() {
            return refuse(format!(
                "{} is a {:?} network of {} inputs; this run's is {:?} of {}",
                weights.source(),
                m.network.hidden_sizes,
                m.network.obs_dim,
                self.learner.net().shape().hidden_sizes,
                self.learner.net().shape().obs_dim
            ));
        }
        if !self.cfg.residual.acts_like(&m.residual) {
            return refuse(format!(
                "{} acts through other residual settings (decision period, bounds, look-ahead)",
                weights.source()
            ));
        }
        weights.load_into(&mut self.learner)?;
        self.learner.adopt_normaliser(weights.normaliser().clone());
        self.started_from = Some(StartingWriter {
            source: weights.source().to_string(),
            weights_sha256: m.weights_sha256.clone(),
            height_range_m: m.height_range_m,
        });
        self.validate_and_keep()
    }

    /// The writer this run started from, if it did ([`start_from`](Self::start_from)).
    pub fn started_from(&self) -> Option<&StartingWriter> {
        self.started_from.as_ref()
    }

    /// Whether the kept policy is the starting writer itself: no later policy validated
    /// better than it (its weights are written back unchanged).
    pub fn keeps_starting_writer(&self) -> bool {
        self.started_from.is_some() && self.best_episode == Some(0)
    }

    /// Whether the hindsight regression is still to run (configured, not yet done).
    pub fn hindsight_pending(&self) -> bool {
        self.cfg.hindsight.prints_per_task > 0 && !self.hindsight_done
    }

    /// The hindsight regression (see the module doc), once, before the first episode: one
    /// validation report per round. `progress(done, total)` is told of every print.
    pub fn run_hindsight(
        &mut self,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<PretrainReport>, TrainError> {
        if !self.hindsight_pending() {
            return Ok(Vec::new());
        }
        let hs = self.cfg.hindsight.clone();
        let settings = RelabelSettings {
            noise_std: hs.noise_std,
            noise_correlation_s: hs.noise_correlation_s,
            max_deviation_lags: hs.max_deviation_lags,
        };
        let act_dim = self.env.action_bounds().len();
        let masked: Vec<usize> = self.env.tasks[0]
            .last_action_entries()
            .map(|r| r.collect())
            .unwrap_or_default();
        let mut observations: Vec<Vec<f64>> = Vec::new();
        let mut actions: Vec<Vec<f64>> = Vec::new();
        // the normalisation is fitted to these and the relabelled ones together
        let mut on_targets: Vec<Vec<f64>> = Vec::new();
        let mut demonstrations = 0;
        let mut reports = Vec::new();
        let total = hs.rounds * self.env.training.len() * hs.prints_per_task;
        let mut done = 0;
        for round in 0..hs.rounds {
            for &t in &self.env.training {
                for k in 0..hs.prints_per_task {
                    let seed = [round, t, k].iter().fold(self.cfg.seed, |h, &v| {
                        (h ^ v as u64)
                            .wrapping_mul(0xd1b5_4a32_d192_ed03)
                            .rotate_left(29)
                    });
                    let task = &self.env.tasks[t];
                    let learner = &self.learner;
                    let mut policy = |obs: &[f64]| {
                        if round == 0 {
                            vec![0.0; act_dim]
                        } else {
                            learner.act_deterministic(obs)
                        }
                    };
                    let mut print = noisy_print(task, &settings, seed, &mut policy)?;
                    on_targets.append(&mut print.observations);
                    if let Some(demo) = relabel(task, &print, &settings, seed)? {
                        observations.extend(demo.observations);
                        actions.extend(demo.actions);
                        demonstrations += 1;
                    }
                    done += 1;
                    progress(done, total);
                }
            }
            if observations.is_empty() {
                // no print replayed within max_deviation_lags: nothing to regress on yet
                let ratio = self.validate()?;
                reports.push(self.keep_hindsight(ratio, round, 0, None, None));
                continue;
            }
            let all: Vec<&[f64]> = observations
                .iter()
                .chain(&on_targets)
                .map(|o| o.as_slice())
                .collect();
            let norm = Normaliser::fit(&all, self.learner.normaliser().reward_scale);
            let loss = regress(
                self.learner.net(),
                &norm,
                &observations,
                &actions,
                &masked,
                &hs,
                self.cfg.seed ^ round as u64,
            );
            self.learner.adopt_normaliser(norm);
            let regressed = self.learner.net().snapshot();
            let mut best_gain = (f64::INFINITY, hs.gains[0]);
            for &gain in &hs.gains {
                self.learner.net_mut().load(&regressed)?;
                self.learner.net_mut().scale_mean_head(gain);
                let ratio = self.validate()?;
                if ratio < best_gain.0 {
                    best_gain = (ratio, gain);
                }
            }
            self.learner.net_mut().load(&regressed)?;
            self.learner.net_mut().scale_mean_head(best_gain.1);
            // the validation is deterministic: the best gain's ratio is this policy's
            reports.push(self.keep_hindsight(
                best_gain.0,
                round,
                demonstrations,
                Some(loss),
                Some(best_gain.1),
            ));
        }
        self.hindsight_done = true;
        Ok(reports)
    }

    /// One training episode, and the validation when due (its report).
    pub fn run_episode(&mut self) -> Result<Option<PretrainReport>, TrainError> {
        self.env.begin_training_episode(self.episodes_done as u64);
        if self.cfg.learner.collector_thread {
            train_episode_with_collector(&mut self.env, &mut self.learner)?;
        } else {
            train_episode(&mut self.env, &mut self.learner)?;
        }
        self.episodes_done += 1;
        if !(self.episodes_done.is_multiple_of(self.cfg.eval_every) || self.is_done()) {
            return Ok(None);
        }
        self.validate_and_keep().map(Some)
    }

    /// Validate the current policy now and keep it if it is the best so far (a run stopped by
    /// a wall-time budget calls this once at the end).
    pub fn validate_and_keep(&mut self) -> Result<PretrainReport, TrainError> {
        let ratio = self.validate()?;
        Ok(self.keep(ratio))
    }

    /// [`keep`](Self::keep) for a hindsight round, its report carrying the round's figures.
    fn keep_hindsight(
        &mut self,
        ratio: f64,
        round: usize,
        demonstrations: usize,
        regression_loss: Option<f64>,
        gain: Option<f64>,
    ) -> PretrainReport {
        self.keep(ratio);
        let last = self.reports.last_mut().expect("keep pushed a report");
        last.hindsight_round = Some(round);
        last.demonstrations = demonstrations;
        last.regression_loss = regression_loss;
        last.gain = gain;
        last.clone()
    }

    /// Keep the current policy if its validation `ratio` is the best so far, and report it.
    fn keep(&mut self, ratio: f64) -> PretrainReport {
        if ratio < self.best_ratio {
            self.best_ratio = ratio;
            self.best_episode = Some(self.episodes_done);
            self.best_params = self.learner.net().snapshot();
            self.best_norm = self.learner.normaliser().clone();
        }
        let report = PretrainReport {
            episode: self.episodes_done,
            validation_ratio: ratio,
            best_ratio: self.best_ratio,
            wall_time_s: self.since_report.elapsed().as_secs_f64(),
            hindsight_round: None,
            demonstrations: 0,
            regression_loss: None,
            gain: None,
            deadband: None,
        };
        self.since_report = Instant::now();
        self.reports.push(report.clone());
        report
    }

    /// Try each of the configured dead bands on the kept policy, on the validation curves, and
    /// keep the best (the residual's own dead band, at which the kept policy was chosen, is
    /// where it starts; a tie keeps the smaller dead band). One report per dead band tried;
    /// [`deadband`](Self::deadband) and [`best_ratio`](Self::best_ratio) then give the choice.
    /// The learner's own policy is left as it was.
    pub fn choose_deadband(&mut self) -> Result<Vec<PretrainReport>, TrainError> {
        let mut candidates = self.cfg.deadbands.clone();
        candidates.sort_by(f64::total_cmp);
        candidates.dedup();
        if candidates.is_empty() {
            return Ok(Vec::new());
        }
        let current = self.learner.net().snapshot();
        let current_norm = self.learner.normaliser().clone();
        self.learner.net_mut().load(&self.best_params)?;
        self.learner.set_normaliser(self.best_norm.clone());
        let mut best = (self.best_ratio, self.deadband());
        let mut reports = Vec::new();
        for &d in &candidates {
            self.env.set_deadband(d)?;
            let ratio = self.validate()?;
            if ratio < best.0 || (ratio == best.0 && d < best.1) {
                best = (ratio, d);
            }
            reports.push(PretrainReport {
                episode: self.episodes_done,
                validation_ratio: ratio,
                best_ratio: best.0,
                wall_time_s: self.since_report.elapsed().as_secs_f64(),
                hindsight_round: None,
                demonstrations: 0,
                regression_loss: None,
                gain: None,
                deadband: Some(d),
            });
            self.since_report = Instant::now();
        }
        self.env.set_deadband(best.1)?;
        self.best_ratio = best.0;
        self.learner.net_mut().load(&current)?;
        self.learner.set_normaliser(current_norm);
        self.reports.extend(reports.iter().cloned());
        Ok(reports)
    }

    /// The dead band the kept policy acts through (the residual's own until
    /// [`choose_deadband`](Self::choose_deadband) has chosen one).
    pub fn deadband(&self) -> f64 {
        // every task acts through the same band (`CurveSetEnv::set_deadband`)
        self.env.task(0).config().deadband
    }

    /// The kept policy's parameters (names, tensors) and normalisation.
    pub fn best(&self) -> (Vec<(String, Tensor)>, &Normaliser) {
        let named = self
            .learner
            .net()
            .names()
            .iter()
            .cloned()
            .zip(self.best_params.iter().map(|t| t.shallow_clone()))
            .collect();
        (named, &self.best_norm)
    }

    /// The episode the kept policy was validated after (`None`: the untrained one).
    pub fn best_episode(&self) -> Option<usize> {
        self.best_episode
    }

    /// Write a checkpoint into `dir` atomically.
    pub fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let tmp = dir.with_extension("tmp");
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| TrainError::checkpoint(&tmp, e))?;
        self.learner.save(&tmp)?;
        let state = PretrainState {
            config: self.cfg.clone(),
            episodes_done: self.episodes_done,
            reports: self.reports.clone(),
            best_ratio: self.best_ratio,
            best_episode: self.best_episode,
            best_norm: self.best_norm.clone(),
            base_scores_m: self.base_scores_m.clone(),
            hindsight_done: self.hindsight_done,
            started_from: self.started_from.clone(),
        };
        let path = tmp.join(PRETRAIN_STATE);
        let json = serde_json::to_vec(&state).map_err(|e| TrainError::checkpoint(&path, e))?;
        std::fs::write(&path, json).map_err(|e| TrainError::checkpoint(&path, e))?;
        crate::trainer::save_kept_policy(&tmp, self.learner.net().names(), &self.best_params)?;
        let _ = std::fs::remove_dir_all(dir);
        std::fs::rename(&tmp, dir).map_err(|e| TrainError::checkpoint(dir, e))?;
        Ok(())
    }

    /// Resume from a checkpoint of the same configuration (`episodes` and `eval_every` may
    /// differ); the tasks are rebuilt (deterministically).
    pub fn load_checkpoint(cfg: PretrainConfig, dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join(PRETRAIN_STATE);
        let bytes = std::fs::read(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let state: PretrainState =
            serde_json::from_slice(&bytes).map_err(|e| TrainError::checkpoint(&path, e))?;
        let mut comparable = cfg.clone();
        comparable.episodes = state.config.episodes;
        comparable.eval_every = state.config.eval_every;
        comparable.deadbands = state.config.deadbands.clone();
        if comparable != state.config {
            return Err(TrainError::checkpoint(
                dir,
                "the pretraining settings differ from the checkpoint's (only --episodes, the validation period and the dead bands tried after training may change)",
            ));
        }
        let mut this = Self::new(cfg)?;
        let learner = Vracer::load(dir)?;
        this.best_params = crate::trainer::load_kept_policy(dir, learner.net().names())?;
        this.learner = learner;
        this.episodes_done = state.episodes_done;
        this.reports = state.reports;
        this.best_ratio = state.best_ratio;
        this.best_episode = state.best_episode;
        this.best_norm = state.best_norm;
        this.hindsight_done = state.hindsight_done;
        this.started_from = state.started_from;
        Ok(this)
    }
}

/// Regress the policy's mean through tanh onto `actions` (in [−1, 1]) at `observations`
/// (normalised by `norm`), blind to the `masked` observation entries (an MLP's): mean squared
/// error, Adam, seeded shuffles. Returns the last pass's mean loss.
fn regress(
    net: &PolicyNet,
    norm: &Normaliser,
    observations: &[Vec<f64>],
    actions: &[Vec<f64>],
    masked: &[usize],
    hs: &HindsightConfig,
    seed: u64,
) -> f64 {
    let n = observations.len();
    let dim = observations[0].len();
    let act_dim = actions[0].len();
    let mut flat = Vec::with_capacity(n * dim);
    for o in observations {
        norm.apply(o, &mut flat);
    }
    let mut x = Tensor::from_slice(&flat).reshape([n as i64, dim as i64]);
    // The masked entries read as their mean (0 after normalisation) while regressing, and
    // the first layer's weights on them are zeroed after, so the cloned policy ignores them.
    if !masked.is_empty() {
        let mut keep = vec![1f32; dim];
        for &c in masked {
            keep[c] = 0.0;
        }
        x *= Tensor::from_slice(&keep);
    }
    // tanh cannot reach ±1: the bound itself is aimed at from just inside
    let y: Vec<f32> = actions
        .iter()
        .flatten()
        .map(|a| a.clamp(-0.98, 0.98) as f32)
        .collect();
    let y = Tensor::from_slice(&y).reshape([n as i64, act_dim as i64]);
    let mut adam = Adam::new(net.params(), 0.9, 0.999, 1e-8);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(13);
    let mut order: Vec<i64> = (0..n as i64).collect();
    let mut last_loss = f64::NAN;
    for _ in 0..hs.epochs {
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let (mut sum, mut batches) = (0.0, 0);
        for chunk in order.chunks(hs.batch_size) {
            let idx = Tensor::from_slice(chunk);
            let (_, mean) = net.forward(&NetInput::Flat(x.index_select(0, &idx)));
            let loss = (mean.tanh() - y.index_select(0, &idx))
                .square()
                .mean(Kind::Float);
            sum += loss.double_value(&[]);
            batches += 1;
            loss.backward();
            adam.step(net.params(), hs.learning_rate);
        }
        last_loss = sum / batches as f64;
    }
    tch::no_grad(|| {
        for &c in masked {
            let _ = net.params()[0].narrow(1, c as i64, 1).zero_();
        }
    });
    last_loss
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_in_unit_range_map_onto_each_tasks_bounds() {
        let bounds = [(-0.03, 0.03), (-0.5, 0.5)];
        assert_eq!(scale_action(&[0.0, 0.0], &bounds), vec![0.0, 0.0]);
        assert_eq!(scale_action(&[1.0, -1.0], &bounds), vec![0.03, -0.5]);
        assert_eq!(scale_action(&[2.0, 0.5], &bounds), vec![0.03, 0.25]);
    }
}
