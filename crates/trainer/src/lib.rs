//! ropetrick trainer: the printing environment over the viscous-thread simulator and the pattern
//! metrics, and V-RACER with Remember-and-Forget Experience Replay on tch (design/rl.md).
//!
//! Modules: `policy` (squashed Gaussian maths), `retrace` (targets), `refer` (c_max, β, η
//! schedules), `buffer` (episode replay memory), `norm` (state/reward normalisation), `net`
//! (MLP/LSTM with V and mean heads), `adam` (optimizer with saveable state), `learner` (the
//! V-RACER step), `env` (the environment trait and episode loops), `point_mass` (a cheap check
//! task), `config` (hyperparameters and their sources), `printing` (the printing environment and
//! its stabilisation), `baselines` (follow, follow-lagged, follow-tangent), `reference` (the
//! follow-tangent reference, plans of offsets on it, the servo), `refine` (ILC then CMA-ES over
//! the path), `cmaes` (separable CMA-ES), `residual` (the residual task: the policy moves the
//! base's reference point), `trainer` (the job's training run, checkpoints, the outcome and the
//! delivered controller).

pub mod adam;
pub mod baselines;
pub mod buffer;
pub mod cmaes;
pub mod config;
pub mod env;
pub mod error;
pub mod learner;
pub mod net;
pub mod norm;
pub mod point_mass;
pub mod policy;
pub mod printing;
pub mod refer;
pub mod reference;
pub mod refine;
pub mod residual;
pub mod retrace;
pub mod trainer;

pub use config::{ValueLossWeighting, VracerConfig};
pub use error::TrainError;
pub use learner::{EpisodeEnd, Vracer};
pub use net::{Activation, NetworkKind};
pub use policy::KlDirection;
pub use printing::{Dof, EnvConfig, LeadIn, Observation, PrintingEnv, place_target, unplace_point};
pub use refine::RefineConfig;
pub use residual::ResidualConfig;
pub use trainer::{
    ActionKind, Algorithm, BaseKind, Delivered, EpisodeReport, RESIDUAL_VALUE_BURN_IN_STEPS,
    Rollout, TrainConfig, TrainOutcome, Trainer,
};
