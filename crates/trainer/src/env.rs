//! The episode loops shared by every environment (the printing task and the cheap point-mass
//! check); the environment interface itself is `printing::env`, re-exported here.

use crate::TrainError;
use crate::learner::{EpisodeEnd, Vracer};
pub use printing::env::{Environment, Step};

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
