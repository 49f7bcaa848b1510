//! The job queue, on SQLite (one host, the default) or PostgreSQL (many hosts): enqueue, claim
//! with a lease, heartbeat, fenced worker writes (progress events, artifacts, finish),
//! cooperative cancel, expired-lease recovery with backoff, and the read side the server uses
//! (job records, event tail, artifact lookup, queue gauges).
//!
//! One [`Queue`] fronts either backend, chosen by URL ([`Queue::connect`]); the two share their
//! types, validation, row decoders and most statements (`$N` placeholders run on both; the
//! PostgreSQL schema defines SQLite's `unixepoch()`), and differ where the dialects must:
//! - **the claim** is one `UPDATE … RETURNING` statement on both; on PostgreSQL its subquery
//!   takes the row `FOR UPDATE SKIP LOCKED`, without which concurrent claimers under READ
//!   COMMITTED can claim one job twice (SQLite's single writer cannot);
//! - **check-then-write transactions** start with `BEGIN IMMEDIATE` on SQLite (the write lock up
//!   front) and lock the rows they check (`FOR UPDATE`, or an advisory lock on an idempotency
//!   key) on PostgreSQL;
//! - **wake-ups**: PostgreSQL triggers `NOTIFY` idle workers of runnable jobs and SSE tails of
//!   new events ([`Queue::wake_ups`]); on SQLite both poll. Notifications are hints: the tables
//!   stay the truth.
//!
//! Every worker write is guarded by `worker_id` and `attempts`, so a worker whose lease was
//! taken over cannot touch the job any more (it gets [`QueueError::LeaseLost`]). State events
//! are written by SQL triggers in the same statement as the state change
//! (migrations/sqlite/0001_jobs.sql, migrations/postgres/0001_schema.sql). Every time is the
//! database's clock, never a worker's.

use std::path::{Component, Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sqlx::Row;
use sqlx::postgres::{PgConnectOptions, PgListener, PgPool, PgPoolOptions, PgRow};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow,
    SqliteSynchronous,
};

use crate::spec::{JobSpec, SpecError};

/// The numbered SQLite migrations of `/migrations/sqlite`, embedded at build time.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/sqlite");

/// The numbered PostgreSQL migrations of `/migrations/postgres`, embedded at build time.
pub static PG_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/postgres");

/// Errors of the queue.
#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    /// The database failed (I/O, lock timeout, corrupt file).
    #[error("database error: {0}")]
    Db(#[from] sqlx::Error),
    /// Applying the migrations failed.
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The spec is invalid.
    #[error("invalid job spec: {0}")]
    Spec(#[from] SpecError),
    /// No job has this id.
    #[error("job {0} not found")]
    NotFound(i64),
    /// The job's state forbids the action.
    #[error("job {id} is {state}: cannot {action}")]
    Conflict {
        /// The job.
        id: i64,
        /// Its current state.
        state: JobState,
        /// What was refused.
        action: &'static str,
    },
    /// The idempotency key was already used for a different spec.
    #[error("idempotency key {key:?} was already used for job {existing_id} with a different spec")]
    IdempotencyConflict {
        /// The key.
        key: String,
        /// The job created with it.
        existing_id: i64,
    },
    /// The worker no longer holds this attempt (lease expired and reclaimed, job cancelled or
    /// finished): it must stop working on the job.
    #[error("lease lost on job {job_id} attempt {attempt} (worker {worker_id})")]
    LeaseLost {
        /// The job.
        job_id: i64,
        /// The attempt the worker thought it held.
        attempt: u32,
        /// The worker.
        worker_id: String,
    },
    /// No study has this id.
    #[error("study {0} not found")]
    StudyNotFound(i64),
    /// Every child of the study has finished: there is nothing left to cancel.
    #[error("study {0} has finished: every job of it is succeeded, failed or cancelled")]
    StudyFinished(i64),
    /// The idempotency key was already used for a different study.
    #[error(
        "idempotency key {key:?} was already used for study {existing_id} with a different request"
    )]
    StudyIdempotencyConflict {
        /// The key.
        key: String,
        /// The study created with it.
        existing_id: i64,
    },
    /// A bad argument (artifact path outside the data dir, empty worker id, ...).
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// The argument.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// A stored row could not be decoded (a bug or a hand-edited database).
    #[error("corrupt row in job {job_id}: {reason}")]
    Corrupt {
        /// The job.
        job_id: i64,
        /// What failed.
        reason: String,
    },
}

impl QueueError {
    /// Whether the database refused because another process held it: SQLite's "database is
    /// locked" (SQLITE_BUSY, SQLITE_LOCKED and their extended codes) after the busy timeout,
    /// PostgreSQL's lock timeout or deadlock, or no pooled connection free in time. A worker
    /// stopped inside its transaction does this; it passes, so a caller may retry.
    pub fn is_busy(&self) -> bool {
        match self {
            QueueError::Db(sqlx::Error::PoolTimedOut) => true,
            QueueError::Db(sqlx::Error::Database(db)) => {
                matches!(
                    db.code().as_deref(),
                    Some("5" | "6" | "261" | "262" | "517" | "55P03" | "40P01")
                ) || db.message().contains("database is locked")
            }
            _ => false,
        }
    }
}

/// Result alias of this module.
pub type Result<T, E = QueueError> = std::result::Result<T, E>;

/// The states of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    /// Waiting for a worker.
    Queued,
    /// Claimed by a worker holding a lease.
    Running,
    /// Finished with a result.
    Succeeded,
    /// Gave up; `error` says why.
    Failed,
    /// Cancelled by a user.
    Cancelled,
}

impl JobState {
    /// Every state, in lifecycle order.
    pub const ALL: [JobState; 5] = [
        JobState::Queued,
        JobState::Running,
        JobState::Succeeded,
        JobState::Failed,
        JobState::Cancelled,
    ];

    /// The name stored in the database and shown by the API.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    /// True for succeeded, failed and cancelled.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobState::Succeeded | JobState::Failed | JobState::Cancelled
        )
    }
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for JobState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        JobState::ALL
            .into_iter()
            .find(|st| st.as_str() == s)
            .ok_or_else(|| {
                format!(
                    "unknown state {s:?}; expected queued, running, succeeded, failed or cancelled"
                )
            })
    }
}

/// Tunables of the queue.
#[derive(Debug, Clone)]
pub struct QueueOptions {
    /// How long a claim or heartbeat holds the job (s). Heartbeat every `lease_s / 3`.
    pub lease_s: f64,
    /// Default number of attempts before a job whose lease keeps expiring fails.
    pub max_attempts: u32,
    /// Backoff before re-running a job whose lease expired: `base · 2^(attempt−1)` seconds.
    pub backoff_base_s: f64,
    /// Pool size of this process.
    pub max_connections: u32,
    /// How long a statement waits for the write lock (SQLite), or for a pooled connection
    /// (PostgreSQL).
    pub busy_timeout: Duration,
}

impl Default for QueueOptions {
    fn default() -> Self {
        Self {
            lease_s: 60.0,
            max_attempts: 3,
            backoff_base_s: 5.0,
            max_connections: 4,
            busy_timeout: Duration::from_secs(10),
        }
    }
}

/// Options of one enqueue.
#[derive(Debug, Clone, Default)]
pub struct EnqueueOptions {
    /// Higher runs first (default 0).
    pub priority: i64,
    /// A repeated enqueue with the same key returns the first job instead of a new one.
    pub idempotency_key: Option<String>,
    /// Overrides [`QueueOptions::max_attempts`].
    pub max_attempts: Option<u32>,
}

/// What enqueue did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Enqueued {
    /// The job id.
    pub id: i64,
    /// False when an earlier job with the same idempotency key was returned.
    pub created: bool,
}

/// What a worker holds while it runs a job; every worker write presents it (fencing).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Lease {
    /// The job.
    pub job_id: i64,
    /// The worker that claimed it.
    pub worker_id: String,
    /// The attempt number (1 for the first claim).
    pub attempt: u32,
}

/// A job handed to a worker by [`Queue::claim`].
#[derive(Debug, Clone)]
pub struct ClaimedJob {
    /// The job id.
    pub id: i64,
    /// The attempt number (1 for the first claim).
    pub attempt: u32,
    /// The normalised spec.
    pub spec: JobSpec,
    /// The worker that claimed it.
    pub worker_id: String,
    /// Attempts allowed in all.
    pub max_attempts: u32,
}

impl ClaimedJob {
    /// The fencing token for this claim.
    pub fn lease(&self) -> Lease {
        Lease {
            job_id: self.id,
            worker_id: self.worker_id.clone(),
            attempt: self.attempt,
        }
    }
}

/// Answer to a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// A user asked to cancel: stop after the current episode and call
    /// [`Queue::finish_cancelled`].
    pub cancel_requested: bool,
}

/// One progress report of a worker (per episode).
#[derive(Debug, Clone)]
pub struct Progress {
    /// Episodes done so far.
    pub episode: u32,
    /// Episodes planned.
    pub episodes: u32,
    /// Best return so far, if any.
    pub best_reward: Option<f64>,
    /// Anything else to stream (e.g. the trainer's EpisodeReport); must be a JSON object or null.
    pub payload: Value,
}

/// The progress summary kept on the job row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ProgressSummary {
    /// Episodes done.
    pub episode: u32,
    /// Episodes planned.
    pub episodes: u32,
    /// Best return so far.
    pub best_reward: Option<f64>,
}

/// A job as the read side sees it.
#[derive(Debug, Clone)]
pub struct JobRecord {
    /// The job id.
    pub id: i64,
    /// Current state.
    pub state: JobState,
    /// The normalised spec as stored (JSON).
    pub spec: Value,
    /// Priority (higher first).
    pub priority: i64,
    /// Attempts so far.
    pub attempts: u32,
    /// Attempts allowed.
    pub max_attempts: u32,
    /// Worker holding or last holding it.
    pub worker_id: Option<String>,
    /// A cancel was asked for while it ran.
    pub cancel_requested: bool,
    /// Latest progress, once the worker reported any.
    pub progress: Option<ProgressSummary>,
    /// Why it failed (or why an attempt was lost).
    pub error: Option<String>,
    /// The idempotency key it was created with.
    pub idempotency_key: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// RFC 3339 UTC, first claim.
    pub started_at: Option<String>,
    /// RFC 3339 UTC, terminal state reached.
    pub finished_at: Option<String>,
    /// The study the job belongs to, if any.
    pub study_id: Option<i64>,
}

/// Kind of a job event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// A state change or a new attempt: payload {state, attempt, error}.
    State,
    /// A progress report: payload {episode, episodes, best_reward, ...}.
    Progress,
}

impl EventKind {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::State => "state",
            EventKind::Progress => "progress",
        }
    }
}

/// One row of the event stream of a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobEvent {
    /// Increasing id (the SSE event id).
    pub id: i64,
    /// The job.
    pub job_id: i64,
    /// The attempt it belongs to.
    pub attempt: u32,
    /// State or progress.
    pub kind: EventKind,
    /// The JSON payload.
    pub payload: Value,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// The files a job attempt writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArtifactKind {
    /// `result.json`: metrics, deposit, nozzle path, target.
    Result,
    /// `reward.csv`: the reward curve.
    RewardCsv,
    /// `path.gcode`.
    Gcode,
    /// `pattern.svg`.
    PatternSvg,
    /// `checkpoint/` (a directory) or a checkpoint file.
    Checkpoint,
    /// `gcode/` (a directory): `<controller>.gcode` for every controller in `result.json`
    /// (`path.gcode` is the delivered one's).
    ControllerGcode,
}

impl ArtifactKind {
    /// Every kind.
    pub const ALL: [ArtifactKind; 6] = [
        ArtifactKind::Result,
        ArtifactKind::RewardCsv,
        ArtifactKind::Gcode,
        ArtifactKind::PatternSvg,
        ArtifactKind::Checkpoint,
        ArtifactKind::ControllerGcode,
    ];

    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            ArtifactKind::Result => "result",
            ArtifactKind::RewardCsv => "reward_csv",
            ArtifactKind::Gcode => "gcode",
            ArtifactKind::PatternSvg => "pattern_svg",
            ArtifactKind::Checkpoint => "checkpoint",
            ArtifactKind::ControllerGcode => "controller_gcode",
        }
    }

    /// The conventional file name inside the attempt directory.
    pub fn file_name(self) -> &'static str {
        match self {
            ArtifactKind::Result => "result.json",
            ArtifactKind::RewardCsv => "reward.csv",
            ArtifactKind::Gcode => "path.gcode",
            ArtifactKind::PatternSvg => "pattern.svg",
            ArtifactKind::Checkpoint => "checkpoint",
            ArtifactKind::ControllerGcode => "gcode",
        }
    }
}

impl FromStr for ArtifactKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        ArtifactKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("unknown artifact kind {s:?}"))
    }
}

/// A recorded artifact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Artifact {
    /// Row id (later rows are newer).
    pub id: i64,
    /// The job.
    pub job_id: i64,
    /// The attempt that wrote it.
    pub attempt: u32,
    /// What it is.
    pub kind: ArtifactKind,
    /// Path relative to the data directory.
    pub path: String,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// Filter and page of [`Queue::list`] (newest first).
#[derive(Debug, Clone, Default)]
pub struct ListQuery {
    /// Only jobs in this state.
    pub state: Option<JobState>,
    /// Only jobs with a smaller id (the cursor: the last id of the previous page).
    pub before_id: Option<i64>,
    /// Page size (clamped to 1..=500).
    pub limit: u32,
}

/// `<data_dir>/ropetrick.db`: the database file the server and the workers share.
pub fn db_path(data_dir: &Path) -> PathBuf {
    data_dir.join("ropetrick.db")
}

/// `<data_dir>/artifacts/<job>/<attempt>/`: where a job attempt writes its files.
pub fn artifact_dir(data_dir: &Path, job_id: i64, attempt: u32) -> PathBuf {
    data_dir.join(artifact_rel_dir(job_id, attempt))
}

/// `artifacts/<job>/<attempt>`: the attempt directory relative to the data directory.
pub fn artifact_rel_dir(job_id: i64, attempt: u32) -> PathBuf {
    PathBuf::from("artifacts")
        .join(job_id.to_string())
        .join(attempt.to_string())
}

/// The job columns every read selects, with times as RFC 3339 UTC (a macro so that the SQL
/// stays a literal: sqlx refuses dynamic strings).
macro_rules! job_columns {
    () => {
        "id, state, spec, priority, attempts, max_attempts, worker_id, cancel_requested, \
         progress_episode, progress_episodes, best_reward, error, idempotency_key, \
         created_at AS created_at_s, \
         started_at AS started_at_s, \
         finished_at AS finished_at_s, \
         (SELECT study_jobs.study_id FROM study_jobs WHERE study_jobs.job_id = jobs.id) AS study_id"
    };
}

mod studies;
pub use studies::{NewStudy, StudyCancelled, StudyChild, StudyCreated, StudyRecord};

/// A physical print's trace stored with a finished job, and its comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PrintRecord {
    /// Row id (later rows are newer).
    pub id: i64,
    /// The job.
    pub job_id: i64,
    /// The uploader's name for it.
    pub label: Option<String>,
    /// The comparison as computed when it was stored (JSON object).
    pub comparison: serde_json::Value,
    /// RFC 3339 UTC.
    pub created_at: String,
}

macro_rules! artifact_columns {
    () => {
        "id, job_id, attempt, kind, path, created_at AS at"
    };
}

/// Which database a [`Queue`] runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// One SQLite file (one host).
    Sqlite,
    /// A PostgreSQL server (any number of hosts).
    Postgres,
}

impl Backend {
    /// `sqlite` or `postgres`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sqlite => "sqlite",
            Self::Postgres => "postgres",
        }
    }
}

/// Where the queue lives, parsed from `--database-url` / `ROPETRICK_DATABASE_URL`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DatabaseUrl {
    /// `sqlite://PATH` or a bare path: a SQLite file (created if missing).
    Sqlite(PathBuf),
    /// `postgres://…` or `postgresql://…`: a PostgreSQL database (it must exist).
    Postgres(String),
}

impl DatabaseUrl {
    /// The default: `sqlite://<data_dir>/ropetrick.db`.
    pub fn default_for(data_dir: &Path) -> Self {
        Self::Sqlite(db_path(data_dir))
    }

    /// The URL as `--database-url` takes it (with its password: not for logs).
    pub fn to_url(&self) -> String {
        match self {
            Self::Sqlite(path) => format!("sqlite://{}", path.display()),
            Self::Postgres(url) => url.clone(),
        }
    }

    /// The URL for logs and `/readyz`, with any password replaced by `***`.
    pub fn redacted(&self) -> String {
        match self {
            Self::Sqlite(path) => format!("sqlite://{}", path.display()),
            Self::Postgres(url) => redact_password(url),
        }
    }

    /// The backend this URL selects.
    pub fn backend(&self) -> Backend {
        match self {
            Self::Sqlite(_) => Backend::Sqlite,
            Self::Postgres(_) => Backend::Postgres,
        }
    }
}

impl FromStr for DatabaseUrl {
    type Err = QueueError;

    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim();
        if s.is_empty() {
            return Err(QueueError::Invalid {
                field: "database_url",
                reason: "is empty; give sqlite://PATH or postgres://USER@HOST:PORT/DATABASE".into(),
            });
        }
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            // Checked here so that a typo fails at start, not at the first query.
            s.parse::<PgConnectOptions>()
                .map_err(|e| QueueError::Invalid {
                    field: "database_url",
                    reason: format!("{}: {e}", redact_password(s)),
                })?;
            return Ok(Self::Postgres(s.to_string()));
        }
        if let Some(path) = s.strip_prefix("sqlite://") {
            if path.is_empty() {
                return Err(QueueError::Invalid {
                    field: "database_url",
                    reason:
                        "sqlite:// needs a file path, e.g. sqlite:///var/lib/ropetrick/ropetrick.db"
                            .into(),
                });
            }
            return Ok(Self::Sqlite(PathBuf::from(path)));
        }
        if let Some((scheme, _)) = s.split_once("://") {
            return Err(QueueError::Invalid {
                field: "database_url",
                reason: format!(
                    "unknown scheme {scheme:?}: use sqlite://PATH or postgres://USER@HOST:PORT/DATABASE"
                ),
            });
        }
        Ok(Self::Sqlite(PathBuf::from(s)))
    }
}

fn redact_password(url: &str) -> String {
    // postgres://user:secret@host/db -> postgres://user:***@host/db
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let Some((userinfo, host)) = rest.split_once('@') else {
        return url.to_string();
    };
    match userinfo.split_once(':') {
        Some((user, _)) => format!("{scheme}://{user}:***@{host}"),
        None => url.to_string(),
    }
}

#[derive(Debug, Clone)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Shortest idle-in-transaction timeout, s: a busy machine may pause a process between two
/// statements of one transaction for a good fraction of a second, and a test's lease of 0.1 s
/// must not end such a session.
pub const IDLE_IN_TRANSACTION_MIN_S: f64 = 5.0;

/// The options of every PostgreSQL session the queue opens: the URL's, and
/// `idle_in_transaction_session_timeout` = one lease, at least [`IDLE_IN_TRANSACTION_MIN_S`].
/// A worker stopped while it holds a
/// transaction (a SIGSTOP, a VM pause, a long GC) would otherwise keep its row locks for as
/// long as it is stopped, and a claim, which skips locked rows, could never take its job over.
/// With the timeout the server ends that session after one lease; the worker finds its lease
/// lost when it wakes. Every transaction here is a few statements long, far below a lease.
pub fn postgres_session_options(
    url: &str,
    opts: &QueueOptions,
) -> std::result::Result<PgConnectOptions, sqlx::Error> {
    let idle_ms = (opts.lease_s.max(IDLE_IN_TRANSACTION_MIN_S) * 1e3).ceil() as u64;
    Ok(url.parse::<PgConnectOptions>()?.options([(
        "idle_in_transaction_session_timeout",
        format!("{idle_ms}ms"),
    )]))
}

/// The job queue; cheap to clone (a connection pool).
#[derive(Debug, Clone)]
pub struct Queue {
    pool: Pool,
    opts: QueueOptions,
    /// When this process last recovered expired leases from `claim` (shared by clones).
    last_reap: std::sync::Arc<std::sync::Mutex<Option<std::time::Instant>>>,
}

/// `claim` recovers expired leases at most this often per process: often enough that a lost
/// job comes back within half a second of its lease running out, rarely enough that eight
/// busy workers do not spend most of their claims reaping.
const CLAIM_REAP_EVERY: Duration = Duration::from_millis(500);

/// Runs `$body` with `$pool` bound to the backend's pool and `$pg` telling which it is: the body
/// is compiled once per backend, so one text serves both wherever the SQL is the same.
macro_rules! on_pool {
    ($queue:expr, $pool:ident, $pg:ident => $body:expr) => {
        match &$queue.pool {
            Pool::Sqlite($pool) => {
                #[allow(unused_variables)]
                let $pg = false;
                $body
            }
            Pool::Postgres($pool) => {
                #[allow(unused_variables)]
                let $pg = true;
                $body
            }
        }
    };
}

/// A transaction for a check-then-write: SQLite takes its write lock up front (so
/// busy_timeout applies instead of a SQLITE_BUSY on the read-to-write upgrade); PostgreSQL
/// starts a plain READ COMMITTED transaction and the statements lock the rows they check.
macro_rules! begin_write {
    ($pool:expr, $pg:expr) => {
        if $pg {
            $pool.begin().await?
        } else {
            $pool.begin_with("BEGIN IMMEDIATE").await?
        }
    };
}

/// SQL that differs by dialect: `sql!(pg, "SQLite text", "PostgreSQL text")`.
macro_rules! sql {
    ($pg:expr, $sqlite:expr, $postgres:expr) => {
        if $pg { $postgres } else { $sqlite }
    };
}

pub(crate) use {begin_write, on_pool, sql};

impl Queue {
    /// Opens (creating if needed) the SQLite file at `path` with default options and applies
    /// the migrations.
    pub async fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, QueueOptions::default()).await
    }

    /// Opens the SQLite file at `path` with explicit options.
    pub async fn open_with(path: impl AsRef<Path>, opts: QueueOptions) -> Result<Self> {
        Self::connect(&DatabaseUrl::Sqlite(path.as_ref().to_path_buf()), opts).await
    }

    /// Opens the queue at `url` (SQLite or PostgreSQL) and applies that dialect's migrations
    /// (on PostgreSQL under sqlx's advisory lock, so workers starting together are safe). A
    /// SQLite file is created if missing; a PostgreSQL database must exist.
    pub async fn connect(url: &DatabaseUrl, opts: QueueOptions) -> Result<Self> {
        if !(opts.lease_s.is_finite() && opts.lease_s > 0.0) {
            return Err(QueueError::Invalid {
                field: "lease_s",
                reason: "must be a positive number of seconds".into(),
            });
        }
        if opts.max_attempts == 0 {
            return Err(QueueError::Invalid {
                field: "max_attempts",
                reason: "must be at least 1".into(),
            });
        }
        let pool = match url {
            DatabaseUrl::Sqlite(path) => {
                // sqlx takes no lock while migrating SQLite, and switching a new file to WAL
                // can answer "database is locked" at once without waiting: so processes
                // opening one file together (a server and its workers on a fresh data
                // directory) take an exclusive lock on a file beside it while they connect
                // and migrate, one after the other.
                let lock_path = PathBuf::from(format!("{}-migrate.lock", path.display()));
                let lock = std::fs::File::create(&lock_path).map_err(|e| QueueError::Invalid {
                    field: "database_url",
                    reason: format!("creating {}: {e}", lock_path.display()),
                })?;
                let lock = tokio::task::spawn_blocking(move || lock.lock().map(|()| lock))
                    .await
                    .map_err(|e| QueueError::Invalid {
                        field: "database_url",
                        reason: format!("waiting for the migration lock: {e}"),
                    })?
                    .map_err(|e| QueueError::Invalid {
                        field: "database_url",
                        reason: format!("locking {}: {e}", lock_path.display()),
                    })?;
                let connect = SqliteConnectOptions::new()
                    .filename(path)
                    .create_if_missing(true)
                    .journal_mode(SqliteJournalMode::Wal)
                    .synchronous(SqliteSynchronous::Normal)
                    .busy_timeout(opts.busy_timeout)
                    .foreign_keys(true);
                let opened = async {
                    let pool = SqlitePoolOptions::new()
                        .max_connections(opts.max_connections.max(1))
                        .connect_with(connect)
                        .await?;
                    MIGRATOR.run(&pool).await?;
                    Ok::<_, QueueError>(pool)
                }
                .await;
                drop(lock);
                Pool::Sqlite(opened?)
            }
            DatabaseUrl::Postgres(url) => {
                let connect = postgres_session_options(url, &opts)?;
                // One plain connection first: an unreachable server or a refused login then
                // says why at once, instead of the pool's "timed out" after busy_timeout.
                use sqlx::Connection;
                sqlx::PgConnection::connect_with(&connect)
                    .await?
                    .close()
                    .await?;
                let pool = PgPoolOptions::new()
                    .max_connections(opts.max_connections.max(1))
                    .acquire_timeout(opts.busy_timeout)
                    .connect_with(connect)
                    .await?;
                PG_MIGRATOR.run(&pool).await?;
                Pool::Postgres(pool)
            }
        };
        Ok(Self {
            pool,
            opts,
            last_reap: Default::default(),
        })
    }

    /// The backend in use.
    pub fn backend(&self) -> Backend {
        match self.pool {
            Pool::Sqlite(_) => Backend::Sqlite,
            Pool::Postgres(_) => Backend::Postgres,
        }
    }

    /// The options in force.
    pub fn options(&self) -> &QueueOptions {
        &self.opts
    }

    /// Closes the pool (waits for connections to return).
    pub async fn close(&self) {
        on_pool!(self, pool, _pg => pool.close().await)
    }

    /// Checks that the database answers and the migrations are applied (for `/readyz`).
    pub async fn ping(&self) -> Result<()> {
        let (applied, expected): (i64, usize) = on_pool!(self, pool, pg => {
            let applied = sqlx::query_scalar("SELECT COUNT(*) FROM _sqlx_migrations WHERE success")
                .fetch_one(pool)
                .await?;
            (applied, sql!(pg, &MIGRATOR, &PG_MIGRATOR).iter().count())
        });
        let expected = expected as i64;
        if applied < expected {
            return Err(QueueError::Invalid {
                field: "migrations",
                reason: format!("{applied} of {expected} applied"),
            });
        }
        Ok(())
    }

    /// Wake-ups on `topic`: on PostgreSQL one listening connection of its own, on SQLite none
    /// ([`WakeUps::wait`] is then a plain sleep, i.e. the caller polls).
    pub async fn wake_ups(&self, topic: WakeTopic) -> Result<WakeUps> {
        match &self.pool {
            Pool::Sqlite(_) => Ok(WakeUps { listener: None }),
            Pool::Postgres(pool) => {
                let mut listener = PgListener::connect_with(pool).await?;
                listener.listen(topic.channel()).await?;
                Ok(WakeUps {
                    listener: Some(listener),
                })
            }
        }
    }

    /// Normalises and stores a job as `queued`. With an idempotency key already used for the
    /// same spec, returns that job (`created: false`); for a different spec, an error.
    pub async fn enqueue(&self, spec: JobSpec, opts: EnqueueOptions) -> Result<Enqueued> {
        let spec = spec.normalised()?;
        let spec_json = serde_json::to_string(&spec).map_err(|e| QueueError::Invalid {
            field: "spec",
            reason: e.to_string(),
        })?;
        if let Some(key) = &opts.idempotency_key
            && (key.is_empty() || key.len() > 255)
        {
            return Err(QueueError::Invalid {
                field: "idempotency_key",
                reason: "must be 1 to 255 characters".into(),
            });
        }
        let max_attempts = opts.max_attempts.unwrap_or(self.opts.max_attempts);
        if max_attempts == 0 {
            return Err(QueueError::Invalid {
                field: "max_attempts",
                reason: "must be at least 1".into(),
            });
        }
        // ON CONFLICT DO NOTHING serialises two enqueues with one key on both backends (on
        // PostgreSQL the second insert waits for the first to commit), so the SELECT after a
        // conflict always finds the first job.
        let (inserted, existing) = on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            let inserted: Option<i64> = sqlx::query_scalar(
                "INSERT INTO jobs (spec, spec_version, priority, max_attempts, idempotency_key) \
                 VALUES ($1, $2, $3, $4, $5) \
                 ON CONFLICT (idempotency_key) DO NOTHING RETURNING id",
            )
            .bind(&spec_json)
            .bind(i64::from(spec.spec_version))
            .bind(opts.priority)
            .bind(i64::from(max_attempts))
            .bind(&opts.idempotency_key)
            .fetch_optional(&mut *tx)
            .await?;
            let existing: Option<(i64, String)> = match inserted {
                Some(_) => None,
                None => Some(
                    sqlx::query_as("SELECT id, spec FROM jobs WHERE idempotency_key = $1")
                        .bind(opts.idempotency_key.as_deref().unwrap_or_default())
                        .fetch_one(&mut *tx)
                        .await?,
                ),
            };
            tx.commit().await?;
            (inserted, existing)
        });
        match (inserted, existing) {
            (Some(id), _) => Ok(Enqueued { id, created: true }),
            (None, Some((id, stored))) => {
                let same =
                    serde_json::from_str::<Value>(&stored).ok() == serde_json::to_value(&spec).ok();
                if !same {
                    return Err(QueueError::IdempotencyConflict {
                        key: opts.idempotency_key.clone().unwrap_or_default(),
                        existing_id: id,
                    });
                }
                Ok(Enqueued { id, created: false })
            }
            (None, None) => unreachable!("a conflict always reads the existing job"),
        }
    }

    /// Takes the next runnable job (highest priority, then oldest), marks it running for
    /// `worker_id` with a fresh lease, and returns it. Expired leases are recovered first (at
    /// most every half second, or a quarter lease if that is shorter, per process).
    pub async fn claim(&self, worker_id: &str) -> Result<Option<ClaimedJob>> {
        if worker_id.is_empty() {
            return Err(QueueError::Invalid {
                field: "worker_id",
                reason: "must not be empty".into(),
            });
        }
        if self.reap_due() {
            self.reap_expired().await?;
        }
        let claimed: Option<(i64, i64, String, i64)> = on_pool!(self, pool, pg => {
            sqlx::query_as(sql!(
                pg,
                "UPDATE jobs SET state = 'running', worker_id = $1, attempts = attempts + 1, \
                        lease_until = unixepoch('subsec') + $2, heartbeat_at = unixepoch('subsec'), \
                        started_at = COALESCE(started_at, unixepoch('subsec')) \
                 WHERE id = (SELECT id FROM jobs \
                             WHERE state = 'queued' AND run_at <= unixepoch('subsec') \
                             ORDER BY priority DESC, run_at, id LIMIT 1) \
                 RETURNING id, attempts, spec, max_attempts",
                // Without SKIP LOCKED two claimers can both pick the row before either
                // updates it, and the second re-claims it once the first commits.
                "UPDATE jobs SET state = 'running', worker_id = $1, attempts = attempts + 1, \
                        lease_until = unixepoch('subsec') + $2, heartbeat_at = unixepoch('subsec'), \
                        started_at = COALESCE(started_at, unixepoch('subsec')) \
                 WHERE id = (SELECT id FROM jobs \
                             WHERE state = 'queued' AND run_at <= unixepoch('subsec') \
                             ORDER BY priority DESC, run_at, id LIMIT 1 \
                             FOR UPDATE SKIP LOCKED) \
                 RETURNING id, attempts, spec, max_attempts"
            ))
            .bind(worker_id)
            .bind(self.opts.lease_s)
            .fetch_optional(pool)
            .await?
        });
        let Some((id, attempt, spec_json, max_attempts)) = claimed else {
            return Ok(None);
        };
        let spec = JobSpec::from_json(&spec_json).map_err(|e| QueueError::Corrupt {
            job_id: id,
            reason: format!("stored spec does not parse: {e}"),
        })?;
        Ok(Some(ClaimedJob {
            id,
            attempt: attempt as u32,
            spec,
            worker_id: worker_id.to_string(),
            max_attempts: max_attempts as u32,
        }))
    }

    fn reap_due(&self) -> bool {
        let every = CLAIM_REAP_EVERY.min(Duration::from_secs_f64(self.opts.lease_s / 4.0));
        let mut last = self.last_reap.lock().unwrap_or_else(|p| p.into_inner());
        let now = std::time::Instant::now();
        if last.is_some_and(|at| now.duration_since(at) < every) {
            return false;
        }
        *last = Some(now);
        true
    }

    fn lease_lost(lease: &Lease) -> QueueError {
        QueueError::LeaseLost {
            job_id: lease.job_id,
            attempt: lease.attempt,
            worker_id: lease.worker_id.clone(),
        }
    }

    /// Renews the lease. Tells whether a cancel was requested; `LeaseLost` means stop at once.
    pub async fn heartbeat(&self, lease: &Lease) -> Result<Heartbeat> {
        let flag: Option<i64> = on_pool!(self, pool, _pg => {
            sqlx::query_scalar(
                "UPDATE jobs SET lease_until = unixepoch('subsec') + $4, heartbeat_at = unixepoch('subsec') \
                 WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running' \
                 RETURNING cancel_requested",
            )
            .bind(lease.job_id)
            .bind(&lease.worker_id)
            .bind(i64::from(lease.attempt))
            .bind(self.opts.lease_s)
            .fetch_optional(pool)
            .await?
        });
        match flag {
            Some(f) => Ok(Heartbeat {
                cancel_requested: f != 0,
            }),
            None => Err(Self::lease_lost(lease)),
        }
    }

    /// Records one progress report (an event row plus the job's summary) and renews the lease.
    /// Returns the event id and whether a cancel was requested.
    pub async fn progress(&self, lease: &Lease, progress: &Progress) -> Result<(i64, Heartbeat)> {
        if let Some(b) = progress.best_reward
            && !b.is_finite()
        {
            return Err(QueueError::Invalid {
                field: "best_reward",
                reason: "must be finite".into(),
            });
        }
        let mut payload = match &progress.payload {
            Value::Object(m) => m.clone(),
            Value::Null => Map::new(),
            _ => {
                return Err(QueueError::Invalid {
                    field: "payload",
                    reason: "must be a JSON object or null".into(),
                });
            }
        };
        payload.insert("episode".into(), progress.episode.into());
        payload.insert("episodes".into(), progress.episodes.into());
        payload.insert(
            "best_reward".into(),
            progress.best_reward.map_or(Value::Null, Value::from),
        );
        let payload = Value::Object(payload).to_string();

        // The UPDATE comes first: it locks the job row, which orders this job's events by
        // commit on PostgreSQL as well (the SSE tail relies on it).
        on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            let flag: Option<i64> = sqlx::query_scalar(
                "UPDATE jobs SET progress_episode = $4, progress_episodes = $5, best_reward = $6, \
                        lease_until = unixepoch('subsec') + $7, heartbeat_at = unixepoch('subsec') \
                 WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running' \
                 RETURNING cancel_requested",
            )
            .bind(lease.job_id)
            .bind(&lease.worker_id)
            .bind(i64::from(lease.attempt))
            .bind(i64::from(progress.episode))
            .bind(i64::from(progress.episodes))
            .bind(progress.best_reward)
            .bind(self.opts.lease_s)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(flag) = flag else {
                return Err(Self::lease_lost(lease));
            };
            let event_id: i64 = sqlx::query_scalar(
                "INSERT INTO job_events (job_id, attempt, kind, payload) \
                 VALUES ($1, $2, 'progress', $3) RETURNING id",
            )
            .bind(lease.job_id)
            .bind(i64::from(lease.attempt))
            .bind(&payload)
            .fetch_one(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok((
                event_id,
                Heartbeat {
                    cancel_requested: flag != 0,
                },
            ))
        })
    }

    /// Records a file the attempt wrote (write the file first: the row is the commit point).
    /// `rel_path` is relative to the data directory, normally under
    /// [`artifact_rel_dir`]`(job, attempt)`. Recording the same kind again replaces the row.
    pub async fn add_artifact(
        &self,
        lease: &Lease,
        kind: ArtifactKind,
        rel_path: impl AsRef<Path>,
    ) -> Result<()> {
        let rel_path = rel_path.as_ref();
        if rel_path.as_os_str().is_empty()
            || rel_path
                .components()
                .any(|c| !matches!(c, Component::Normal(_)))
        {
            return Err(QueueError::Invalid {
                field: "rel_path",
                reason: format!(
                    "{} must be a relative path without `..`",
                    rel_path.display()
                ),
            });
        }
        let path = rel_path.to_str().ok_or_else(|| QueueError::Invalid {
            field: "rel_path",
            reason: "must be valid UTF-8".into(),
        })?;
        on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            // On PostgreSQL the row lock keeps the lease from changing hands until commit.
            let held: Option<i64> = sqlx::query_scalar(sql!(
                pg,
                "SELECT id FROM jobs WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running'",
                "SELECT id FROM jobs WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running' \
                 FOR UPDATE"
            ))
            .bind(lease.job_id)
            .bind(&lease.worker_id)
            .bind(i64::from(lease.attempt))
            .fetch_optional(&mut *tx)
            .await?;
            if held.is_none() {
                return Err(Self::lease_lost(lease));
            }
            // Replace rather than update, so the newest row always has the highest id.
            sqlx::query("DELETE FROM artifacts WHERE job_id = $1 AND attempt = $2 AND kind = $3")
                .bind(lease.job_id)
                .bind(i64::from(lease.attempt))
                .bind(kind.as_str())
                .execute(&mut *tx)
                .await?;
            sqlx::query(
                "INSERT INTO artifacts (job_id, attempt, kind, path) VALUES ($1, $2, $3, $4)",
            )
            .bind(lease.job_id)
            .bind(i64::from(lease.attempt))
            .bind(kind.as_str())
            .bind(path)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
        });
        Ok(())
    }

    async fn finish(&self, lease: &Lease, state: JobState, error: Option<&str>) -> Result<()> {
        let rows = on_pool!(self, pool, _pg => {
            sqlx::query(
                "UPDATE jobs SET state = $4, error = $5, finished_at = unixepoch('subsec'), lease_until = NULL \
                 WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running'",
            )
            .bind(lease.job_id)
            .bind(&lease.worker_id)
            .bind(i64::from(lease.attempt))
            .bind(state.as_str())
            .bind(error)
            .execute(pool)
            .await?
            .rows_affected()
        });
        if rows == 0 {
            return Err(Self::lease_lost(lease));
        }
        Ok(())
    }

    /// Marks the job succeeded (record its artifacts first).
    pub async fn finish_succeeded(&self, lease: &Lease) -> Result<()> {
        self.finish(lease, JobState::Succeeded, None).await
    }

    /// Marks the job failed with a reason a user can act on. Terminal: not retried.
    pub async fn finish_failed(&self, lease: &Lease, reason: &str) -> Result<()> {
        self.finish(lease, JobState::Failed, Some(reason)).await
    }

    /// Marks the job cancelled (after the worker saw `cancel_requested`).
    pub async fn finish_cancelled(&self, lease: &Lease) -> Result<()> {
        self.finish(lease, JobState::Cancelled, Some("cancelled by request"))
            .await
    }

    /// Gives the job back (worker shutting down): queued again at once, and the attempt does
    /// not count, so the next claim gets the same attempt number and resumes from its
    /// checkpoint. A job with a pending cancel becomes cancelled instead.
    pub async fn release(&self, lease: &Lease) -> Result<()> {
        let rows = on_pool!(self, pool, _pg => {
            sqlx::query(
                "UPDATE jobs SET \
                     state = CASE WHEN cancel_requested = 1 THEN 'cancelled' ELSE 'queued' END, \
                     finished_at = CASE WHEN cancel_requested = 1 THEN unixepoch('subsec') END, \
                     error = CASE WHEN cancel_requested = 1 THEN 'cancelled by request' ELSE error END, \
                     attempts = attempts - 1, worker_id = NULL, lease_until = NULL, run_at = unixepoch('subsec') \
                 WHERE id = $1 AND worker_id = $2 AND attempts = $3 AND state = 'running'",
            )
            .bind(lease.job_id)
            .bind(&lease.worker_id)
            .bind(i64::from(lease.attempt))
            .execute(pool)
            .await?
            .rows_affected()
        });
        if rows == 0 {
            return Err(Self::lease_lost(lease));
        }
        Ok(())
    }

    /// Asks to cancel a job: a queued job is cancelled at once; a running one gets its flag set
    /// (the worker stops between episodes). Returns the state after the call; a finished job
    /// answers `Conflict`.
    pub async fn cancel(&self, id: i64) -> Result<JobState> {
        on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            // Locked on PostgreSQL so that a claim cannot slip between the read and the write.
            let state: Option<String> = sqlx::query_scalar(sql!(
                pg,
                "SELECT state FROM jobs WHERE id = $1",
                "SELECT state FROM jobs WHERE id = $1 FOR UPDATE"
            ))
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
            let state = parse_state(id, state.ok_or(QueueError::NotFound(id))?)?;
            let new_state = match state {
                JobState::Queued => {
                    sqlx::query(
                        "UPDATE jobs SET state = 'cancelled', cancel_requested = 1, \
                             error = 'cancelled by request', finished_at = unixepoch('subsec') \
                         WHERE id = $1",
                    )
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                    JobState::Cancelled
                }
                JobState::Running => {
                    sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = $1")
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    JobState::Running
                }
                terminal => {
                    return Err(QueueError::Conflict {
                        id,
                        state: terminal,
                        action: "cancel a finished job",
                    });
                }
            };
            tx.commit().await?;
            Ok(new_state)
        })
    }

    /// Whether a cancel was requested for the job (the worker reads this between episodes).
    pub async fn cancel_requested(&self, id: i64) -> Result<bool> {
        let flag: Option<i64> = on_pool!(self, pool, _pg => {
            sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = $1")
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        flag.map(|f| f != 0).ok_or(QueueError::NotFound(id))
    }

    /// Recovers running jobs whose lease expired: with attempts left they go back to `queued`
    /// after a backoff; out of attempts they fail with the reason; with a pending cancel they
    /// become cancelled. Returns how many jobs were touched. Safe to run from any process: on
    /// PostgreSQL a second reaper's UPDATE waits on the rows the first one locked and then
    /// finds them no longer expired.
    pub async fn reap_expired(&self) -> Result<u64> {
        let (cancelled, failed, requeued) = on_pool!(self, pool, pg => {
            let mut tx = begin_write!(pool, pg);
            let cancelled = sqlx::query(
                "UPDATE jobs SET state = 'cancelled', error = 'cancelled by request (worker lost)', \
                     finished_at = unixepoch('subsec'), lease_until = NULL \
                 WHERE state = 'running' AND lease_until < unixepoch('subsec') AND cancel_requested = 1",
            )
            .execute(&mut *tx)
            .await?
            .rows_affected();
            let failed = sqlx::query(
                "UPDATE jobs SET state = 'failed', finished_at = unixepoch('subsec'), lease_until = NULL, \
                     error = 'gave up after ' || attempts || ' attempts: the lease of worker ' || \
                             COALESCE(worker_id, '?') || ' expired (the worker stopped or crashed)' \
                 WHERE state = 'running' AND lease_until < unixepoch('subsec') AND attempts >= max_attempts",
            )
            .execute(&mut *tx)
            .await?
            .rows_affected();
            let requeued = sqlx::query(sql!(
                pg,
                "UPDATE jobs SET state = 'queued', lease_until = NULL, \
                     run_at = unixepoch('subsec') + $1 * (1 << MIN(MAX(attempts - 1, 0), 20)), \
                     error = 'attempt ' || attempts || ' lost: the lease of worker ' || \
                             COALESCE(worker_id, '?') || ' expired' \
                 WHERE state = 'running' AND lease_until < unixepoch('subsec') AND attempts < max_attempts",
                "UPDATE jobs SET state = 'queued', lease_until = NULL, \
                     run_at = unixepoch('subsec') + $1 * (1 << LEAST(GREATEST(attempts - 1, 0), 20)::int), \
                     error = 'attempt ' || attempts || ' lost: the lease of worker ' || \
                             COALESCE(worker_id, '?') || ' expired' \
                 WHERE state = 'running' AND lease_until < unixepoch('subsec') AND attempts < max_attempts"
            ))
            .bind(self.opts.backoff_base_s)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            tx.commit().await?;
            (cancelled, failed, requeued)
        });
        let n = cancelled + failed + requeued;
        if n > 0 {
            tracing::info!(
                cancelled,
                failed,
                requeued,
                "recovered jobs with expired leases"
            );
        }
        Ok(n)
    }

    /// One job, or `None`.
    pub async fn get(&self, id: i64) -> Result<Option<JobRecord>> {
        on_pool!(self, pool, _pg => {
            let row = sqlx::query(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE id = $1"
            ))
            .bind(id)
            .fetch_optional(pool)
            .await?;
            row.map(|r| job_from_row(&r)).transpose()
        })
    }

    /// A page of jobs, newest first. Pass the last id of a page as `before_id` for the next.
    pub async fn list(&self, q: &ListQuery) -> Result<Vec<JobRecord>> {
        let limit = i64::from(q.limit.clamp(1, 500));
        on_pool!(self, pool, _pg => {
            let rows = sqlx::query(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE ($1 IS NULL OR state = $1) AND ($2 IS NULL OR id < $2) \
                 ORDER BY id DESC LIMIT $3"
            ))
            .bind(q.state.map(JobState::as_str))
            .bind(q.before_id)
            .bind(limit)
            .fetch_all(pool)
            .await?;
            rows.iter().map(job_from_row).collect()
        })
    }

    /// Events of a job with id > `after_id`, oldest first, at most `limit` (clamped to 1..=1000).
    pub async fn events_after(
        &self,
        job_id: i64,
        after_id: i64,
        limit: u32,
    ) -> Result<Vec<JobEvent>> {
        on_pool!(self, pool, _pg => {
            let rows = sqlx::query(
                "SELECT id, job_id, attempt, kind, payload, created_at AS at \
                 FROM job_events WHERE job_id = $1 AND id > $2 ORDER BY id LIMIT $3",
            )
            .bind(job_id)
            .bind(after_id)
            .bind(i64::from(limit.clamp(1, 1000)))
            .fetch_all(pool)
            .await?;
            rows.iter().map(|r| event_from_row(job_id, r)).collect()
        })
    }

    /// Every artifact of a job, oldest first.
    pub async fn artifacts(&self, job_id: i64) -> Result<Vec<Artifact>> {
        on_pool!(self, pool, _pg => {
            let rows = sqlx::query(concat!(
                "SELECT ",
                artifact_columns!(),
                " FROM artifacts WHERE job_id = $1 ORDER BY id"
            ))
            .bind(job_id)
            .fetch_all(pool)
            .await?;
            rows.iter().map(|r| artifact_from_row(job_id, r)).collect()
        })
    }

    /// Stores a print's trace and comparison with job `job_id`; returns the stored record.
    /// `NotFound` when there is no such job.
    pub async fn add_print(
        &self,
        job_id: i64,
        label: Option<&str>,
        comparison: &serde_json::Value,
    ) -> Result<PrintRecord> {
        let text = comparison.to_string();
        let (id, at) = on_pool!(self, pool, _pg => {
            let row = sqlx::query(
                "INSERT INTO prints (job_id, label, comparison) \
                 SELECT id, $2, $3 FROM jobs WHERE id = $1 \
                 RETURNING id, created_at AS at",
            )
            .bind(job_id)
            .bind(label)
            .bind(&text)
            .fetch_optional(pool)
            .await?
            .ok_or(QueueError::NotFound(job_id))?;
            (row.int("id")?, row.time("at")?)
        });
        Ok(PrintRecord {
            id,
            job_id,
            label: label.map(str::to_string),
            comparison: comparison.clone(),
            created_at: at,
        })
    }

    /// The prints stored with a job, oldest first.
    pub async fn prints(&self, job_id: i64) -> Result<Vec<PrintRecord>> {
        on_pool!(self, pool, _pg => {
            let rows = sqlx::query(
                "SELECT id, label, comparison, created_at AS at \
                 FROM prints WHERE job_id = $1 ORDER BY id",
            )
            .bind(job_id)
            .fetch_all(pool)
            .await?;
            rows.iter().map(|r| print_from_row(job_id, r)).collect()
        })
    }

    /// The newest artifact of a kind for a job (any attempt), e.g. the latest checkpoint to
    /// resume from, or the G-code of the successful attempt.
    pub async fn latest_artifact(
        &self,
        job_id: i64,
        kind: ArtifactKind,
    ) -> Result<Option<Artifact>> {
        on_pool!(self, pool, _pg => {
            let row = sqlx::query(concat!(
                "SELECT ",
                artifact_columns!(),
                " FROM artifacts WHERE job_id = $1 AND kind = $2 ORDER BY id DESC LIMIT 1"
            ))
            .bind(job_id)
            .bind(kind.as_str())
            .fetch_optional(pool)
            .await?;
            row.map(|r| artifact_from_row(job_id, &r)).transpose()
        })
    }

    /// The newest checkpoint of a job, to resume a reclaimed job from.
    pub async fn latest_checkpoint(&self, job_id: i64) -> Result<Option<Artifact>> {
        self.latest_artifact(job_id, ArtifactKind::Checkpoint).await
    }

    /// Number of jobs in each state (every state listed, zeros included).
    pub async fn counts_by_state(&self) -> Result<Vec<(JobState, i64)>> {
        let rows: Vec<(String, i64)> = on_pool!(self, pool, _pg => {
            sqlx::query_as("SELECT state, COUNT(*) FROM jobs GROUP BY state")
                .fetch_all(pool)
                .await?
        });
        Ok(JobState::ALL
            .into_iter()
            .map(|st| {
                let n = rows
                    .iter()
                    .find(|(s, _)| s == st.as_str())
                    .map_or(0, |(_, n)| *n);
                (st, n)
            })
            .collect())
    }

    /// Age in seconds of the oldest queued job, if any.
    pub async fn oldest_queued_age_s(&self) -> Result<Option<f64>> {
        let age: Option<f64> = on_pool!(self, pool, _pg => {
            sqlx::query_scalar(
                "SELECT unixepoch('subsec') - MIN(created_at) FROM jobs WHERE state = 'queued'",
            )
            .fetch_one(pool)
            .await?
        });
        Ok(age)
    }
}

/// What [`Queue::wake_ups`] listens for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WakeTopic {
    /// A job became runnable (enqueued, given back, re-queued): for idle workers.
    Jobs,
    /// A job event was written: for SSE tails. The wake-up carries the job id.
    Events,
}

impl WakeTopic {
    fn channel(self) -> &'static str {
        match self {
            Self::Jobs => "ropetrick_jobs",
            Self::Events => "ropetrick_events",
        }
    }
}

/// A stream of hints that the queue changed ([`Queue::wake_ups`]).
#[derive(Debug)]
pub struct WakeUps {
    listener: Option<PgListener>,
}

impl WakeUps {
    /// Waits until a notification arrives (`Some(job id)`) or `timeout` passes (`None`). On
    /// SQLite it always sleeps the whole timeout. A lost PostgreSQL connection is reopened on
    /// the next call (notifications sent meanwhile are missed; the caller's poll covers them).
    pub async fn wait(&mut self, timeout: Duration) -> Option<i64> {
        let Some(listener) = &mut self.listener else {
            tokio::time::sleep(timeout).await;
            return None;
        };
        match tokio::time::timeout(timeout, listener.recv()).await {
            Ok(Ok(n)) => Some(n.payload().parse().unwrap_or(0)),
            Ok(Err(error)) => {
                tracing::warn!(%error, "queue notifications failed; polling until they are back");
                tokio::time::sleep(timeout).await;
                None
            }
            Err(_elapsed) => None,
        }
    }

    /// Whether notifications can arrive (PostgreSQL) or every wait is a poll (SQLite).
    pub fn notifies(&self) -> bool {
        self.listener.is_some()
    }
}

/// Unix seconds (the database clock) as RFC 3339 UTC with milliseconds, the form every API
/// time takes: `2026-12-17T16:58:23.123Z`.
pub(crate) fn rfc3339(unix_s: f64) -> String {
    let ms = (unix_s * 1000.0).floor() as i128;
    let t = time::OffsetDateTime::from_unix_timestamp_nanos(ms * 1_000_000)
        .unwrap_or(time::OffsetDateTime::UNIX_EPOCH);
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second(),
        t.millisecond()
    )
}

/// Column access both backends' rows share, so one decoder serves both.
pub(crate) trait QueueRow {
    fn int(&self, col: &str) -> Result<i64>;
    fn opt_int(&self, col: &str) -> Result<Option<i64>>;
    fn text(&self, col: &str) -> Result<String>;
    fn opt_text(&self, col: &str) -> Result<Option<String>>;
    fn opt_real(&self, col: &str) -> Result<Option<f64>>;
    /// A unix-seconds column as RFC 3339 UTC.
    fn time(&self, col: &str) -> Result<String> {
        self.opt_time(col)?.ok_or_else(|| {
            QueueError::Db(sqlx::Error::ColumnDecode {
                index: col.to_string(),
                source: "unexpected NULL time".into(),
            })
        })
    }
    /// A nullable unix-seconds column as RFC 3339 UTC.
    fn opt_time(&self, col: &str) -> Result<Option<String>> {
        Ok(self.opt_real(col)?.map(rfc3339))
    }
}

macro_rules! impl_queue_row {
    ($($row:ty),*) => {$(
        impl QueueRow for $row {
            fn int(&self, col: &str) -> Result<i64> {
                Ok(self.try_get(col)?)
            }
            fn opt_int(&self, col: &str) -> Result<Option<i64>> {
                Ok(self.try_get(col)?)
            }
            fn text(&self, col: &str) -> Result<String> {
                Ok(self.try_get(col)?)
            }
            fn opt_text(&self, col: &str) -> Result<Option<String>> {
                Ok(self.try_get(col)?)
            }
            fn opt_real(&self, col: &str) -> Result<Option<f64>> {
                Ok(self.try_get(col)?)
            }
        }
    )*};
}
impl_queue_row!(SqliteRow, PgRow);

fn parse_state(job_id: i64, s: String) -> Result<JobState> {
    s.parse()
        .map_err(|reason| QueueError::Corrupt { job_id, reason })
}

fn job_from_row(r: &impl QueueRow) -> Result<JobRecord> {
    let id = r.int("id")?;
    let spec = r.text("spec")?;
    let episode = r.opt_int("progress_episode")?;
    let episodes = r.opt_int("progress_episodes")?;
    let best_reward = r.opt_real("best_reward")?;
    Ok(JobRecord {
        id,
        state: parse_state(id, r.text("state")?)?,
        spec: serde_json::from_str(&spec).map_err(|e| QueueError::Corrupt {
            job_id: id,
            reason: format!("spec: {e}"),
        })?,
        priority: r.int("priority")?,
        attempts: r.int("attempts")? as u32,
        max_attempts: r.int("max_attempts")? as u32,
        worker_id: r.opt_text("worker_id")?,
        cancel_requested: r.int("cancel_requested")? != 0,
        progress: episode.map(|e| ProgressSummary {
            episode: e as u32,
            episodes: episodes.unwrap_or(0) as u32,
            best_reward,
        }),
        error: r.opt_text("error")?,
        idempotency_key: r.opt_text("idempotency_key")?,
        created_at: r.time("created_at_s")?,
        started_at: r.opt_time("started_at_s")?,
        finished_at: r.opt_time("finished_at_s")?,
        study_id: r.opt_int("study_id")?,
    })
}

fn artifact_from_row(job_id: i64, r: &impl QueueRow) -> Result<Artifact> {
    Ok(Artifact {
        id: r.int("id")?,
        job_id: r.int("job_id")?,
        attempt: r.int("attempt")? as u32,
        kind: r
            .text("kind")?
            .parse()
            .map_err(|reason| QueueError::Corrupt { job_id, reason })?,
        path: r.text("path")?,
        created_at: r.time("at")?,
    })
}

fn event_from_row(job_id: i64, r: &impl QueueRow) -> Result<JobEvent> {
    let kind = match r.text("kind")?.as_str() {
        "state" => EventKind::State,
        "progress" => EventKind::Progress,
        other => {
            return Err(QueueError::Corrupt {
                job_id,
                reason: format!("event kind {other:?}"),
            });
        }
    };
    let payload = r.text("payload")?;
    Ok(JobEvent {
        id: r.int("id")?,
        job_id: r.int("job_id")?,
        attempt: r.int("attempt")? as u32,
        kind,
        payload: serde_json::from_str(&payload).map_err(|e| QueueError::Corrupt {
            job_id,
            reason: format!("event payload: {e}"),
        })?,
        created_at: r.time("at")?,
    })
}

fn print_from_row(job_id: i64, r: &impl QueueRow) -> Result<PrintRecord> {
    let text = r.text("comparison")?;
    let comparison = serde_json::from_str(&text).map_err(|e| QueueError::Corrupt {
        job_id,
        reason: format!("a stored print's comparison is not JSON: {e}"),
    })?;
    Ok(PrintRecord {
        id: r.int("id")?,
        job_id,
        label: r.opt_text("label")?,
        comparison,
        created_at: r.time("at")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn database_urls_select_the_backend_and_bad_ones_are_refused_with_the_reason() {
        assert_eq!(
            "sqlite:///var/lib/r/ropetrick.db"
                .parse::<DatabaseUrl>()
                .unwrap(),
            DatabaseUrl::Sqlite("/var/lib/r/ropetrick.db".into())
        );
        assert_eq!(
            "data/ropetrick.db".parse::<DatabaseUrl>().unwrap(),
            DatabaseUrl::Sqlite("data/ropetrick.db".into())
        );
        let pg: DatabaseUrl = "postgres://rt:secret@db.lab:5432/ropetrick"
            .parse()
            .unwrap();
        assert_eq!(pg.backend(), Backend::Postgres);
        assert_eq!(pg.redacted(), "postgres://rt:***@db.lab:5432/ropetrick");
        assert_eq!(
            "postgresql://db/ropetrick"
                .parse::<DatabaseUrl>()
                .unwrap()
                .backend(),
            Backend::Postgres
        );
        for (bad, says) in [
            ("", "is empty"),
            ("sqlite://", "needs a file path"),
            ("mysql://db/ropetrick", "unknown scheme \"mysql\""),
            ("postgres://db:notaport/x", "postgres://db:notaport/x"),
        ] {
            let err = bad.parse::<DatabaseUrl>().unwrap_err().to_string();
            assert!(
                err.contains("database_url") && err.contains(says),
                "{bad:?}: {err}"
            );
        }
    }

    #[test]
    fn database_times_are_rfc3339_utc_with_milliseconds() {
        assert_eq!(rfc3339(0.0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(1_797_526_703.123_9), "2026-12-17T16:58:23.123Z");
    }
}
