//! The simulator's typed error: every failure carries the simulated time and its cause.

/// Why a simulation could not be built or continued.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A parameter or input is out of range.
    #[error("invalid parameter `{field}`: {reason}")]
    InvalidParameter {
        /// The field, as a dotted path (`fluid.viscosity_pa_s`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A non-finite value appeared in the state.
    #[error("non-finite {what} at t = {t_s} s")]
    NonFinite {
        /// Simulated time in s.
        t_s: f64,
        /// Which quantity.
        what: String,
    },
    /// A step was rejected even at the smallest allowed time step.
    #[error("no convergence at t = {t_s} s with dt = {dt_s} s: {cause}")]
    NoConvergence {
        /// Simulated time in s.
        t_s: f64,
        /// The last time step tried, in s.
        dt_s: f64,
        /// Why the last try was rejected.
        cause: String,
    },
    /// The nozzle left the allowed poses (touched the plate, or tilted to horizontal).
    #[error("invalid nozzle pose at t = {t_s} s: {reason}")]
    InvalidPose {
        /// Simulated time in s.
        t_s: f64,
        /// What is wrong.
        reason: String,
    },
    /// The thread pinched off: an edge thinned below 2% of the nozzle radius (capillary
    /// breakup, which the model does not follow through).
    #[error("thread pinched off at t = {t_s} s, height {z_m} m (radius {radius_m} m)")]
    Breakup {
        /// Simulated time in s.
        t_s: f64,
        /// Height of the neck in m.
        z_m: f64,
        /// Radius of the neck in m.
        radius_m: f64,
    },
    /// The thread has more vertices than `numerics.max_vertices`.
    #[error("too many vertices ({count}) at t = {t_s} s")]
    TooManyVertices {
        /// Simulated time in s.
        t_s: f64,
        /// Vertex count.
        count: usize,
    },
}

impl SimError {
    pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> Self {
        SimError::InvalidParameter {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}
