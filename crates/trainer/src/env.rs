//! The environment interface the learner trains on, and the episode loop shared by every
//! environment (the printing task and the cheap point-mass check).

use crate::TrainError;
use crate::learner::{EpisodeEnd, Vracer};

/// One environment step's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The next observation.
    pub obs: Vec<f64>,
    /// The reward received on arriving there.
    pub reward: f64,
    /// Whether and how the episode ended.
    pub end: Option<EpisodeEnd>,
}

/// A continuous-control task with bounded actions.
pub trait Environment {
    /// Observation dimension.
    fn obs_dim(&self) -> usize;
    /// Per-dimension action bounds (lo, hi).
    fn action_bounds(&self) -> Vec<(f64, f64)>;
    /// Start an episode; the first observation.
    fn reset(&mut self) -> Result<Vec<f64>, TrainError>;
    /// Apply an action (within the bounds).
    fn step(&mut self, action: &[f64]) -> Result<Step, TrainError>;
}

/// What one episode gave.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Sum of raw rewards.
    pub episode_return: f64,
    /// Steps taken.
    pub length_steps: usize,
    /// How it ended.
    pub end: EpisodeEnd,
}

/// One training episode: act stochastically, record every transition (gradient steps run as
/// they fall due).
pub fn train_episode<E: Environment + ?Sized>(
    env: &mut E,
    learner: &mut Vracer,
) -> Result<EpisodeSummary, TrainError> {
    let obs = env.reset()?;
    learner.begin_episode(&obs)?;
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let act = learner.act();
        let step = env.step(&act.action)?;
        total += step.reward;
        steps += 1;
        learner.record(&act, step.reward, &step.obs, step.end)?;
        if let Some(end) = step.end {
            return Ok(EpisodeSummary {
                episode_return: total,
                length_steps: steps,
                end,
            });
        }
    }
}

/// One deterministic episode (mean actions), nothing recorded.
pub fn evaluate_episode<E: Environment + ?Sized>(
    env: &mut E,
    learner: &Vracer,
) -> Result<EpisodeSummary, TrainError> {
    let mut history = env.reset()?;
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let action = learner.act_deterministic(&history);
        let step = env.step(&action)?;
        total += step.reward;
        steps += 1;
        history.extend_from_slice(&step.obs);
        if let Some(end) = step.end {
            return Ok(EpisodeSummary {
                episode_return: total,
                length_steps: steps,
                end,
            });
        }
    }
}
