//! ropetrick printing: the printing task over the viscous-thread simulator and the pattern
//! metrics, and every controller of it that needs no neural network. It links no libtorch, so
//! the server, the non-learning commands and other languages' bindings can drive it.
//!
//! Modules: `env` (the environment interface every learner trains on), `curves` (the seeded
//! curve distribution a generalist policy trains on), `task` (the printing
//! environment and its stabilisation), `baselines` (follow, follow-lagged, follow-tangent),
//! `reference` (the follow-tangent reference, plans of offsets on it, the servo), `refine` (ILC
//! then CMA-ES over the path), `cmaes` (separable CMA-ES), `residual` (the residual task: a
//! policy moves the base's reference point), `hindsight` (a print relabelled as its own target:
//! the residual actions that wrote it, as supervised pairs), `robustness` (a path replayed open loop with
//! multiplicative action noise), `error` (the crate's error type).

pub mod baselines;
pub mod cmaes;
pub mod curves;
pub mod env;
pub mod error;
pub mod hindsight;
pub mod reference;
pub mod refine;
pub mod residual;
pub mod robustness;
pub mod task;

pub use env::{Environment, EpisodeEnd, RngState, Step};
pub use error::PrintingError;
pub use refine::RefineConfig;
pub use residual::ResidualConfig;
pub use task::{
    Dof, EnvConfig, EpisodeState, LeadIn, Observation, PrintingEnv, place_target,
    start_heading_rad, unplace_point,
};

/// JSON has no infinities: serde_json writes them as `null`, and this reads `null` back as the
/// +∞ it stood for (best-so-far scores before anything was scored).
pub fn null_as_inf<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}
