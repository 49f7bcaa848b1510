//! The episode loops shared by every environment (the printing task and the cheap point-mass
//! check): in one thread, or with the collector on its own thread beside the learner's gradient
//! steps ([`train_episode_with_collector`]); the environment interface itself is
//! `printing::env`, re-exported here.

use crate::TrainError;
use crate::learner::{Actor, EpisodeEnd, Vracer};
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

/// One training episode with the collector on its own thread: a frozen copy of the policy as it
/// is now acts the whole episode there, while this thread runs the gradient steps that the
/// episodes stored before it made due; the new episode is stored when both are done, and its
/// gradient steps run beside the next episode. The policy that acts is therefore one episode
/// behind the learner (V-RACER learns off-policy; ReF-ER's importance weights see it). Nothing
/// depends on which thread finishes first, so one seed still gives one result.
pub fn train_episode_with_collector<E: Environment + Send + ?Sized>(
    env: &mut E,
    learner: &mut Vracer,
) -> Result<EpisodeSummary, TrainError> {
    let mut actor = learner.actor();
    let (collected, trained) = std::thread::scope(|scope| {
        let collector = scope.spawn(|| collect_episode(env, &mut actor));
        let trained = learner.train_due();
        let collected = collector
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (collected, trained)
    });
    let summary = collected?;
    trained?;
    learner.store_actor_episode(actor)?;
    Ok(summary)
}

/// Act one stochastic episode with `actor`, recording every transition.
fn collect_episode<E: Environment + ?Sized>(
    env: &mut E,
    actor: &mut Actor,
) -> Result<EpisodeSummary, TrainError> {
    let obs = env.reset()?;
    actor.begin_episode(&obs)?;
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let act = actor.act();
        let step = env.step(&act.action)?;
        total += step.reward;
        steps += 1;
        actor.record(&act, step.reward, &step.obs, step.end)?;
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
    evaluate_episode_with(env, |history| learner.act_deterministic(history))
}

/// One episode acting by `act` on the flattened states so far, nothing recorded.
pub fn evaluate_episode_with<E: Environment + ?Sized>(
    env: &mut E,
    act: impl Fn(&[f64]) -> Vec<f64>,
) -> Result<EpisodeSummary, TrainError> {
    let mut history = env.reset()?;
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let action = act(&history);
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
