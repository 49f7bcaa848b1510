//! The printing crate's error type: every failure names what went wrong and where.

use thiserror::Error;

/// Errors of the printing task (configuration, simulation, target and metrics).
#[derive(Debug, Error)]
pub enum PrintingError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field, dotted path (e.g. `env.max_steps`).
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
}

impl PrintingError {
    /// Shorthand for [`PrintingError::InvalidConfig`].
    pub fn config(field: &str, reason: impl Into<String>) -> Self {
        PrintingError::InvalidConfig {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}
