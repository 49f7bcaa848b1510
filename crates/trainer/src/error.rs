//! The trainer's error type: every failure names what went wrong and where.

use thiserror::Error;

/// Errors of the trainer (configuration, the printing task, torch, checkpoint I/O).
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
    /// The printing task failed (its configuration, the simulator, the target or the metrics).
    #[error(transparent)]
    Printing(#[from] printing::PrintingError),
    /// libtorch reported an error.
    #[error("torch error: {0}")]
    Torch(#[from] tch::TchError),
    /// Pretrained weights were refused (damaged, of another layout, or unreadable).
    #[error("pretrained weights {location}: {reason}")]
    Pretrained {
        /// Where they were read from.
        location: String,
        /// Why they were refused, and what to do.
        reason: String,
    },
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
