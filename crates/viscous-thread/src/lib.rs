//! ropetrick's viscous-thread simulator: a Discrete Viscous Thread (centreline + spin) falling
//! from a 5-DOF nozzle onto a plate (optionally a moving belt), where it coils, meanders or
//! lays straight. Pure and synchronous: no files, no threads, no async.
//!
//! Module map:
//! - [`params`]: fluid, nozzle, numerics, the named configurations and their validation;
//! - `sim`: the state, the time step, emission, sticking, remeshing and queries
//!   ([`Simulation`]);
//! - [`analysis`]: measuring a deposited coil (frequency, radius, laying speed);
//! - [`resolution`]: shape-agnostic deposit measures and the convergence study of a parameter
//!   set against its 2× finer numerics;
//! - [`config`] (feature `serde`): the `ropetrick simulate` CONFIG/RESULT contract and [`config::run`];
//! - `band`, `jet`, `vec3`: banded Cholesky, steady-jet initial profile, 3-vector helpers.
//!
//! ```
//! use viscous_thread::{NozzlePose, SimParams, Simulation};
//! let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.02)).unwrap();
//! sim.advance([0.0; 5], 0.05).unwrap();
//! assert!(sim.deposited_len() > 0);
//! ```

pub mod analysis;
mod band;
#[cfg(feature = "serde")]
pub mod config;
mod error;
mod jet;
pub mod params;
pub mod resolution;
mod sim;
mod vec3;

pub use error::SimError;
pub use params::{Fluid, INERTIAL_FINENESS, NozzleParams, Numerics, SimParams};
pub use sim::{
    ContactPoint, DEPOSIT_CHECK_POINTS, DepositedPoint, NozzlePose, NozzleVelocity, SimStats,
    Simulation, ThreadSpec, VertexKind, VertexState,
};
