//! The environment interface every learner trains on: bounded continuous actions, one
//! observation vector per step, and how an episode ends; plus the serialisable random-stream
//! position that environments and learners checkpoint.

use crate::PrintingError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeEnd {
    /// A terminal state: V(s_T) = 0 (invalid height).
    Terminal,
    /// A time limit or the target's end: bootstrap from V(s_T).
    Truncated,
}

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
    fn reset(&mut self) -> Result<Vec<f64>, PrintingError>;
    /// Apply an action (within the bounds).
    fn step(&mut self, action: &[f64]) -> Result<Step, PrintingError>;
}

/// A serialisable ChaCha8 position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte seed.
    pub seed: [u8; 32],
    /// Stream id.
    pub stream: u64,
    /// Word position, as a decimal string (u128).
    pub word_pos: String,
}

impl RngState {
    /// Capture.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// Restore.
    pub fn restore(&self) -> Result<ChaCha8Rng, PrintingError> {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        let pos: u128 = self
            .word_pos
            .parse()
            .map_err(|e| PrintingError::config("rng.word_pos", format!("{e}")))?;
        rng.set_word_pos(pos);
        Ok(rng)
    }
}
