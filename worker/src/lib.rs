//! ropetrick `worker`: the glue between the job queue and the trainer.
//!
//! - [`convert`]: a job spec (`jobs::JobSpec`) into simulator + trainer parameters.
//! - [`artifacts`]: the files a finished training leaves (result.json, reward.csv, path.gcode,
//!   pattern.svg), shared by the worker and `ropetrick train`.
//! - [`run`]: the worker loop: claim, train off the async runtime, heartbeat, progress,
//!   periodic checkpoints, cooperative cancel, resume on a reclaimed job, finish.

pub mod artifacts;
pub mod convert;
pub mod run;

pub use artifacts::{ArtifactContext, WrittenArtifact, printability_of, write_artifacts};
pub use convert::convert;
pub use run::{WorkerConfig, load_pretrained, run_worker};
