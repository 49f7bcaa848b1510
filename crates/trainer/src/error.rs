//! The trainer's error type: every failure names what went wrong and where.

use thiserror::Error;

/// Errors of the trainer (configuration, simulation, torch, checkpoint I/O).
#[derive(Debug, Error)]
pub enum TrainError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field, dotted path (e.g. `learner.batch_size`).
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The simulator failed outside an episode (during stabilisation or a baseline run).
    #[error("simulation failed during {during}: {message}")]
    Simulation {
        /// The phase: "stabilisation", "baseline follow", ...
        during: String,
        /// The simulator's message.
        message: String,
    },
    /// The target or the metrics could not be computed.
    #[error("pattern error during {during}: {message}")]
    Pattern {
        /// The phase.
        during: String,
        /// The pattern crate's message.
        message: String,
    },
    /// libtorch reported an error.
    #[error("torch error: {0}")]
    Torch(#[from] tch::TchError),
    /// Reading or writing a checkpoint failed.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file or directory.
        path: String,
        /// What failed.
        message: String,
    },
}

impl TrainError {
    /// Shorthand for [`TrainError::InvalidConfig`].
    pub fn config(field: &str, reason: impl Into<String>) -> Self {
        TrainError::InvalidConfig {
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`TrainError::Checkpoint`].
    pub fn checkpoint(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        TrainError::Checkpoint {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}
