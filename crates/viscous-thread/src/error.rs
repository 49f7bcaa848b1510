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
    /// The thread pinched off with surface tension acting: an edge thinned below 2% of the
    /// nozzle radius (capillary breakup, which the model does not follow through).
    #[error("thread pinched off at t = {t_s} s, height {z_m} m (radius {radius_m} m)")]
    Breakup {
        /// Simulated time in s.
        t_s: f64,
        /// Height of the neck in m.
        z_m: f64,
        /// Radius of the neck in m.
        radius_m: f64,
    },
    /// The numerics do not resolve the run: either the deposit is laid in steps too coarse
    /// for its own curvature (over the last `DEPOSIT_CHECK_POINTS` deposited points the median
    /// turning angle per point exceeds `numerics.max_deposit_turn_rad`: the pattern on the
    /// plate is aliased), or the thread necked below 2% of the nozzle radius without surface
    /// tension (a viscous thread cannot pinch off in finite time without it: the neck is
    /// numerical), or the nozzle is higher than `numerics.inertial_height_lengths`
    /// gravitational-viscous lengths with numerics coarser than `INERTIAL_FINENESS` times the
    /// defaults (checked before the first step and at every `advance`). The message says which
    /// numerics to refine.
    #[error("under-resolved at t = {t_s} s: {reason}; set smaller {refine}")]
    UnderResolved {
        /// Simulated time in s.
        t_s: f64,
        /// What was measured, against which limit.
        reason: String,
        /// The numerics to refine, with their current values.
        refine: String,
    },
    /// The thread is no longer slender where it meets the plate: its radius there exceeds a
    /// quarter of the nozzle's height, so the fluid heaps up instead of falling as a
    /// thread, and the thin-thread model does not hold there (seen with strong capillarity at
    /// low heights).
    #[error(
        "thread no longer slender at t = {t_s} s: radius {radius_m} m on the plate under a nozzle {height_m} m up (more than a quarter of the height); the fluid heaps up and the thin-thread model does not hold: raise the nozzle, or lower the flow rate or the surface tension"
    )]
    NotSlender {
        /// Simulated time in s.
        t_s: f64,
        /// Radius of the thread on the plate, m.
        radius_m: f64,
        /// Nozzle height, m.
        height_m: f64,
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
