//! ropetrick trainer: V-RACER with Remember-and-Forget Experience Replay on tch (Novati &
//! Koumoutsakos 2019) over the `printing` crate's environments, and the job's training run.
//!
//! Modules: `policy` (squashed Gaussian maths), `retrace` (targets), `refer` (c_max, β, η
//! schedules), `buffer` (episode replay memory), `norm` (state/reward normalisation), `net`
//! (MLP/LSTM with V and mean heads), `adam` (optimizer with saveable state), `learner` (the
//! V-RACER step), `env` (the episode loops over `printing::Environment`), `point_mass` (a cheap check
//! task), `config` (hyperparameters and their sources), `trainer` (the job's training run:
//! refine and/or V-RACER, checkpoints, the outcome and the delivered controller), `generalist`
//! (one policy trained across the curve distribution: the curve-set environment and the
//! pretraining run), `pretrained` (pretrained weights: files, manifest, checksum, fit checks).
//!
//! The printing task, the baselines, the reference, refine and the residual task live in the
//! tch-free `printing` crate; they are re-exported here.

pub mod adam;
pub mod buffer;
pub mod config;
pub mod env;
pub mod error;
pub mod generalist;
pub mod learner;
pub mod net;
pub mod norm;
pub mod point_mass;
pub mod policy;
pub mod pretrained;
pub mod refer;
pub mod retrace;
pub mod trainer;

pub use config::{ValueLossWeighting, VracerConfig};
pub use error::TrainError;
pub use learner::{EpisodeEnd, Vracer};
pub use net::{Activation, NetworkKind};
pub use policy::KlDirection;
pub use printing::{
    Dof, EnvConfig, LeadIn, Observation, PrintingEnv, PrintingError, RefineConfig, ResidualConfig,
    baselines, cmaes, curves, place_target, reference, refine, residual, start_heading_rad,
    unplace_point,
};
pub use trainer::{
    ActionKind, Algorithm, BASE_LAG_TURN_MARGIN, BaseKind, BasePrint, Delivered, EpisodeReport,
    FirstLook, FirstZeroShot, InitKind, InitReport, RESIDUAL_VALUE_BURN_IN_STEPS, Rollout,
    TrainConfig, TrainOutcome, Trainer, ZERO_SHOT_DEADBANDS, ZERO_SHOT_FIRST_PAIRS,
    ZERO_SHOT_LAG_TURNS, ZERO_SHOT_MIRRORINGS, ZERO_SHOT_SMOOTHINGS, ZERO_SHOT_STEADY_LAGS,
    ZeroShotChoice, ZeroShotFilter, ZeroShotLists, ZeroShotRivals, beats_on_all_three,
    choose_base_lag_turn, choose_lag_turn, choose_zero_shot_filter,
    choose_zero_shot_filter_after_a_first_look, print_bases, print_zero_shot,
    second_zero_shot_lag_turn,
};
