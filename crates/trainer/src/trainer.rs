//! The training run a job executes: [`Trainer`] stabilises the thread once, trains V-RACER one
//! episode at a time with periodic deterministic evaluations (keeping the best policy),
//! checkpoints and resumes exactly, and finishes by rolling out the best policy and both
//! baselines with the pattern metrics.

use crate::baselines::{self, Baseline};
use crate::env::{Environment, evaluate_episode, train_episode};
use crate::learner::{EpisodeEnd, Vracer};
use crate::net::NetworkKind;
use crate::printing::{EnvConfig, LeadIn, PrintingEnv};
use crate::{TrainError, VracerConfig};
use pattern::Polyline;
use pattern::metrics::{MetricOptions, Metrics};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::Tensor;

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
}

impl TrainConfig {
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
        Ok(())
    }
}

/// One episode's progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// 0-based episode index.
    pub episode: usize,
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
    /// Return of the deterministic evaluation run after this episode, when one was due.
    pub eval_return: Option<f64>,
    /// Mean deviation of that evaluation over the common arc length, m.
    pub eval_mean_deviation_m: Option<f64>,
    /// Best evaluation return so far (the untrained policy is evaluated at the start).
    pub best_return: f64,
    /// Whether the episode ended on an invalid height or a simulator failure.
    pub terminal: bool,
    /// Gradient steps so far.
    pub grad_steps: u64,
}

/// One recorded run for the result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// "policy" | "follow" | "follow-lagged".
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
    /// The best kept policy, deterministic.
    pub policy: Rollout,
    /// `follow` and `follow-lagged`.
    pub baselines: Vec<Rollout>,
    /// Every episode's report.
    pub reward_curve: Vec<EpisodeReport>,
    /// The target as used (placed at the contact point).
    pub target: Polyline,
    /// Episodes trained.
    pub episodes_done: usize,
    /// The stabilisation's measurements.
    pub lead_in: LeadIn,
    /// Episode after which the kept policy was evaluated (None: the untrained one).
    pub best_episode: Option<usize>,
}

#[derive(Serialize, Deserialize)]
struct TrainerState {
    config: TrainConfig,
    episodes_done: usize,
    reward_curve: Vec<EpisodeReport>,
    best_return: f64,
    best_episode: Option<usize>,
}

const TRAINER_STATE: &str = "trainer_state.json";
const BEST_POLICY: &str = "best_policy.ot";

/// A training run.
pub struct Trainer {
    cfg: TrainConfig,
    env: PrintingEnv,
    learner: Vracer,
    episodes_done: usize,
    reward_curve: Vec<EpisodeReport>,
    best_return: f64,
    best_episode: Option<usize>,
    best_params: Vec<Tensor>,
}

fn apply_threads(cfg: &TrainConfig) {
    if let Some(n) = cfg.torch_threads {
        tch::set_num_threads(n as i32);
    }
    tch::manual_seed(cfg.seed as i64);
}

impl Trainer {
    /// Validate, stabilise the thread once, build the network, evaluate the untrained policy.
    pub fn new(cfg: TrainConfig) -> Result<Self, TrainError> {
        cfg.validate()?;
        apply_threads(&cfg);
        let env = PrintingEnv::new(cfg.env.clone())?;
        let learner = Vracer::new(
            cfg.learner.clone(),
            cfg.network,
            env.obs_dim(),
            &env.action_bounds(),
            cfg.seed,
        )?;
        let mut trainer = Trainer {
            best_params: learner.net().snapshot(),
            cfg,
            env,
            learner,
            episodes_done: 0,
            reward_curve: Vec::new(),
            best_return: f64::NEG_INFINITY,
            best_episode: None,
        };
        let (ret, _) = trainer.evaluate()?;
        trainer.best_return = ret;
        Ok(trainer)
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// Episodes trained.
    pub fn episodes_done(&self) -> usize {
        self.episodes_done
    }

    /// Whether `episodes` episodes have been trained (`run_episode` itself never refuses more).
    pub fn is_done(&self) -> bool {
        self.episodes_done >= self.cfg.episodes
    }

    /// The environment.
    pub fn env(&self) -> &PrintingEnv {
        &self.env
    }

    /// The learner.
    pub fn learner(&self) -> &Vracer {
        &self.learner
    }

    /// Every report so far.
    pub fn reward_curve(&self) -> &[EpisodeReport] {
        &self.reward_curve
    }

    /// Deterministic run of the current policy: (return, mean deviation over the common length).
    fn evaluate(&mut self) -> Result<(f64, f64), TrainError> {
        let summary = evaluate_episode(&mut self.env, &self.learner)?;
        Ok((summary.episode_return, mean_deviation(&self.env)))
    }

    /// One training episode, its gradient steps, and the evaluation when due.
    pub fn run_episode(&mut self) -> Result<EpisodeReport, TrainError> {
        let started = Instant::now();
        let summary = train_episode(&mut self.env, &mut self.learner)?;
        let printed_length_m = self.env.printed_length_m();
        let episode = self.episodes_done;
        self.episodes_done += 1;
        let due = self.cfg.eval_every > 0 && self.episodes_done.is_multiple_of(self.cfg.eval_every);
        let (eval_return, eval_dev) = if due {
            let (ret, dev) = self.evaluate()?;
            if ret > self.best_return {
                self.best_return = ret;
                self.best_episode = Some(episode);
                self.best_params = self.learner.net().snapshot();
            }
            (Some(ret), Some(dev))
        } else {
            (None, None)
        };
        let report = EpisodeReport {
            episode,
            episode_return: summary.episode_return,
            length_steps: summary.length_steps,
            printed_length_m,
            beta: self.learner.beta(),
            far_policy_fraction: self.learner.buffer().far_fraction(),
            sigma: self.learner.mean_sigma(),
            wall_time_s: started.elapsed().as_secs_f64(),
            eval_return,
            eval_mean_deviation_m: eval_dev,
            best_return: self.best_return,
            terminal: summary.end == EpisodeEnd::Terminal,
            grad_steps: self.learner.grad_steps(),
        };
        self.reward_curve.push(report.clone());
        Ok(report)
    }

    /// Roll out the best kept policy (deterministic) and both baselines, with metrics.
    pub fn finish(&mut self) -> Result<TrainOutcome, TrainError> {
        let current = self.learner.net().snapshot();
        self.learner.net_mut().load(&self.best_params)?;
        self.env.set_recording(true);
        let policy = evaluate_episode(&mut self.env, &self.learner);
        self.learner.net_mut().load(&current)?;
        let policy = self.rollout("policy", policy?.episode_return)?;
        let mut baselines = Vec::new();
        for b in [Baseline::Follow, Baseline::FollowLagged] {
            let ret = baselines::run(&mut self.env, b, self.cfg.follow_speed_m_s);
            baselines.push(self.rollout(b.name(), ret)?);
        }
        self.env.set_recording(false);
        Ok(TrainOutcome {
            policy,
            baselines,
            reward_curve: self.reward_curve.clone(),
            target: self.env.target().clone(),
            episodes_done: self.episodes_done,
            lead_in: *self.env.lead_in(),
            best_episode: self.best_episode,
        })
    }

    fn rollout(&self, name: &str, episode_return: f64) -> Result<Rollout, TrainError> {
        let print_time_s = self.env.episode_time_s();
        let printed = printed_polyline(&self.env);
        let opts = MetricOptions {
            height_m: Some(self.cfg.env.height_m),
            print_time_s: (print_time_s > 0.0).then_some(print_time_s),
            ..MetricOptions::default()
        };
        let metrics =
            pattern::metrics::evaluate(self.env.target(), &printed, &opts).map_err(|e| {
                TrainError::Pattern {
                    during: format!("metrics of {name}"),
                    message: e.to_string(),
                }
            })?;
        Ok(Rollout {
            name: name.to_string(),
            deposited: self.env.deposited_since_snapshot(),
            nozzle: self
                .env
                .recording()
                .map(|r| r.nozzle.clone())
                .unwrap_or_default(),
            metrics,
            print_time_s,
            episode_return,
        })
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
        };
        let path = tmp.join(TRAINER_STATE);
        let json = serde_json::to_vec(&state).map_err(|e| TrainError::checkpoint(&path, e))?;
        std::fs::write(&path, json).map_err(|e| TrainError::checkpoint(&path, e))?;
        let named: Vec<(String, Tensor)> = self
            .learner
            .net()
            .names()
            .iter()
            .cloned()
            .zip(self.best_params.iter().map(|t| t.shallow_clone()))
            .collect();
        let path = tmp.join(BEST_POLICY);
        Tensor::save_multi(&named, &path).map_err(|e| TrainError::checkpoint(&path, e))?;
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
        cfg.validate()?;
        let path = dir.join(TRAINER_STATE);
        let bytes = std::fs::read(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let state: TrainerState =
            serde_json::from_slice(&bytes).map_err(|e| TrainError::checkpoint(&path, e))?;
        let saved = &state.config;
        for (field, same) in [
            ("env", saved.env == cfg.env),
            ("learner", saved.learner == cfg.learner),
            ("network", saved.network == cfg.network),
            ("seed", saved.seed == cfg.seed),
            (
                "follow_speed_m_s",
                saved.follow_speed_m_s == cfg.follow_speed_m_s,
            ),
        ] {
            if !same {
                return Err(TrainError::checkpoint(
                    dir,
                    format!("`{field}` differs from the checkpoint's"),
                ));
            }
        }
        apply_threads(&cfg);
        let env = PrintingEnv::new(cfg.env.clone())?;
        let learner = Vracer::load(dir)?;
        if learner.net().shape().obs_dim != env.obs_dim() {
            return Err(TrainError::checkpoint(dir, "observation dimension differs"));
        }
        let path = dir.join(BEST_POLICY);
        let tensors = Tensor::load_multi(&path).map_err(|e| TrainError::checkpoint(&path, e))?;
        let map: std::collections::HashMap<String, Tensor> = tensors.into_iter().collect();
        let best_params = learner
            .net()
            .names()
            .iter()
            .map(|n| {
                map.get(n)
                    .map(|t| t.shallow_clone())
                    .ok_or_else(|| TrainError::checkpoint(&path, format!("missing tensor {n}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Trainer {
            cfg,
            env,
            learner,
            episodes_done: state.episodes_done,
            reward_curve: state.reward_curve,
            best_return: state.best_return,
            best_episode: state.best_episode,
            best_params,
        })
    }
}

fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    dir.with_file_name(format!(".{name}.{suffix}"))
}

fn printed_polyline(env: &PrintingEnv) -> Polyline {
    let mut pts = env.printed().to_vec();
    if pts.len() < 2 {
        pts.push(pts[0]);
    }
    Polyline::new(pts).expect("deposited points are finite")
}

/// ∫|target − printed| dS / common length of the episode just run.
fn mean_deviation(env: &PrintingEnv) -> f64 {
    let printed = printed_polyline(env);
    let common = printed.length_m().min(env.target().length_m());
    if common > 0.0 {
        pattern::metrics::deviation_integral(env.target(), &printed, 0.0, common) / common
    } else {
        f64::NAN
    }
}
