//! ropetrick jobs: the versioned job spec ([`JobSpec`]), studies over one varied field
//! ([`study`]), the job queue ([`Queue`]) on SQLite or PostgreSQL, and the artifact store
//! ([`ArtifactStore`]) on a directory or an S3-compatible bucket.
//!
//! The server enqueues normalised specs and reads jobs, events and artifacts; workers claim
//! jobs, heartbeat, report progress, record artifacts and finish, every write fenced by the
//! [`Lease`] they got from [`Queue::claim`]. No tch, nalgebra or pattern here.

#[cfg(feature = "openapi")]
pub mod openapi;
#[cfg(feature = "queue")]
pub mod queue;
pub mod spec;
#[cfg(feature = "queue")]
pub mod store;
pub mod study;
#[cfg(feature = "cli")]
pub mod tuning;

#[cfg(feature = "queue")]
pub use queue::{
    Artifact, ArtifactKind, Backend, ClaimedJob, DatabaseUrl, EnqueueOptions, Enqueued, EventKind,
    Heartbeat, JobEvent, JobRecord, JobState, Lease, ListQuery, NewStudy, PrintRecord, Progress,
    ProgressSummary, Queue, QueueError, QueueOptions, StudyCancelled, StudyChild, StudyCreated,
    StudyRecord, WakeTopic, WakeUps, artifact_dir, artifact_rel_dir, db_path,
};
pub use spec::{
    Action, Algorithm, Base, Configuration, Dof, FitSpec, Fluid, FluidSpec, Init, JobSpec, Network,
    NozzleSpec, Observation, SPEC_VERSION, SpecError, TargetSpec, TrainingSpec,
};
#[cfg(feature = "queue")]
pub use store::{ArtifactStore, StoreError, StoreUrl};
pub use study::{ChildResult, StudyPlan, StudyRequest};
