//! The worker loop: claim a job, convert its spec, train on a blocking thread while the async
//! side heartbeats the lease, write a progress event per episode, checkpoint every few minutes,
//! stop between episodes on cancel or shutdown, and resume a reclaimed job from its last
//! checkpoint. At the end: evaluation and baselines (`Trainer::finish`), the artifacts, and the
//! job marked succeeded; any error marks it failed with a message a user can act on.
//!
//! Training never runs on the async runtime: libtorch and the simulator are CPU-bound and would
//! starve the heartbeat. The training thread reaches the queue through `Handle::block_on`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use jobs::{
    ArtifactKind, ArtifactStore, ClaimedJob, Lease, Progress, Queue, QueueError, QueueOptions,
};
use tokio::runtime::Handle;
use tokio::sync::watch;
use tracing::{Instrument, info, warn};
use trainer::pretrained::{Pretrained, Writers};
use trainer::{TrainConfig, Trainer};

use crate::artifacts::{
    ArtifactContext, CHECKPOINT_DIR, WrittenArtifact, gcode_for, write_artifacts,
};
use crate::convert::convert;

/// How one worker process behaves.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The data directory shared with the server: database and artifacts.
    pub data_dir: PathBuf,
    /// The job queue (`--database-url`); `None` = `sqlite://<data_dir>/ropetrick.db`.
    pub database_url: Option<jobs::DatabaseUrl>,
    /// Where finished artifacts and checkpoints are published (`--artifact-store`); `None` =
    /// `file://<data_dir>/artifacts`, where the worker writes them anyway.
    pub artifact_store: Option<jobs::StoreUrl>,
    /// This worker's id, written with every claim (fencing).
    pub worker_id: String,
    /// Lease length; the heartbeat renews it every third of it.
    pub lease: Duration,
    /// Pause before a job whose lease expired runs again: `base · 2^(attempt−1)`.
    pub retry_backoff: Duration,
    /// Wait between two claim attempts while the queue is empty.
    pub poll_interval: Duration,
    /// Save a checkpoint when this much time has passed since the last one.
    pub checkpoint_every: Duration,
    /// libtorch intra-op threads (`None` = the trainer's default).
    pub torch_threads: Option<usize>,
    /// The pretrained writers `training.init: "pretrained"` jobs start from, each job taking
    /// the one for its height (`None`: every job trains from scratch, and its result says so).
    pub pretrained: Option<Arc<Writers>>,
}

impl WorkerConfig {
    /// Defaults for a worker on `data_dir`: a 60 s lease, 1 s polling, a checkpoint every 3 min.
    pub fn new(data_dir: PathBuf) -> Self {
        Self {
            data_dir,
            database_url: None,
            artifact_store: None,
            worker_id: default_worker_id(),
            lease: Duration::from_secs(60),
            retry_backoff: Duration::from_secs(5),
            poll_interval: Duration::from_secs(1),
            checkpoint_every: Duration::from_secs(180),
            torch_threads: None,
            pretrained: None,
        }
    }
}

/// The pretrained writers jobs start from, each job from the one for its height
/// ([`Writers::for_height`]): the weights in `dir` alone, at every height, when given (a refusal
/// is an error: the operator asked for them), else the ones shipped in the binary (a refusal is
/// logged and jobs train from scratch, saying so in their results).
pub fn load_pretrained(dir: Option<&Path>) -> Result<Option<Arc<Writers>>> {
    match dir {
        Some(dir) => {
            let weights = Pretrained::load_dir(dir)
                .with_context(|| format!("loading the pretrained weights in {}", dir.display()))?;
            info!(from = %dir.display(), sha256 = %weights.manifest().weights_sha256, "pretrained weights loaded");
            Ok(Some(Arc::new(Writers::one(weights))))
        }
        None => match Writers::shipped() {
            Ok(writers) => Ok(Some(Arc::new(writers))),
            Err(error) => {
                warn!(%error, "the shipped pretrained weights are unusable: jobs train from scratch");
                Ok(None)
            }
        },
    }
}

/// `worker-<host>-<pid>-<start time in ms>`: unique per process across the hosts sharing one
/// queue, readable in logs.
pub fn default_worker_id() -> String {
    let started_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".into());
    format!("worker-{host}-{}-{started_ms}", std::process::id())
}

/// The database file in a data directory (shared by the server and every worker).
pub fn db_path(data_dir: &Path) -> PathBuf {
    jobs::db_path(data_dir)
}

/// The newest checkpoint of a job: the highest attempt at or below `attempt` whose directory
/// holds one. Each attempt resumes from the one before and saves into its own directory, so
/// the highest is the furthest along. (A job given back at shutdown keeps its attempt number,
/// so its own directory counts too.)
pub fn latest_checkpoint(data_dir: &Path, job_id: i64, attempt: u32) -> Option<PathBuf> {
    (1..=attempt).rev().find_map(|a| {
        let dir = jobs::artifact_dir(data_dir, job_id, a).join(CHECKPOINT_DIR);
        let has_files = std::fs::read_dir(&dir)
            .map(|mut entries| entries.next().is_some())
            .unwrap_or(false);
        has_files.then_some(dir)
    })
}

/// The checkpoint a claimed job resumes from: the newest one the database records (its row is
/// written, fenced, after every save, so a worker that lost its lease never adds one), from
/// this worker's disk when it saved it itself, else downloaded from the artifact store (a
/// checkpoint another host saved); failing both, the newest one found in this worker's data
/// directory (checkpoints saved before rows were kept).
fn checkpoint_to_resume(
    queue: &Queue,
    handle: &Handle,
    store: &ArtifactStore,
    data_dir: &Path,
    lease: &Lease,
) -> Option<PathBuf> {
    let on_disk = |dir: &Path| {
        std::fs::read_dir(dir)
            .map(|mut entries| entries.next().is_some())
            .unwrap_or(false)
    };
    let recorded = match handle.block_on(queue.latest_checkpoint(lease.job_id)) {
        Ok(row) => row.map(|artifact| artifact.path),
        Err(error) => {
            warn!(%error, "could not read the job's checkpoint row; looking on disk");
            None
        }
    };
    let fetched = recorded.and_then(|path| {
        let local = data_dir.join(&path);
        if on_disk(&local) {
            return Some(local);
        }
        match handle.block_on(store.download_dir(Path::new(&path), &local)) {
            Ok(files) if files > 0 => {
                info!(checkpoint = %path, files, "downloaded the recorded checkpoint from the artifact store");
                Some(local)
            }
            Ok(_) => {
                warn!(checkpoint = %path, "the recorded checkpoint is not in the artifact store");
                None
            }
            Err(error) => {
                warn!(%error, checkpoint = %path, "could not download the recorded checkpoint");
                None
            }
        }
    });
    fetched.or_else(|| latest_checkpoint(data_dir, lease.job_id, lease.attempt))
}

/// Publishes a file or directory this attempt wrote under `data_dir` and gives the artifact path
/// its row records. With the default store (the data directory itself) that is the file where
/// it lies. Otherwise it is uploaded first; a checkpoint, which is rewritten in place at every
/// save, goes under a fresh key each time (`checkpoint/<steps>-<ms>/`), so that keys stay
/// immutable.
async fn publish(
    store: &ArtifactStore,
    data_dir: &Path,
    kind: ArtifactKind,
    local: &Path,
    checkpoint_label: &str,
) -> Result<PathBuf> {
    let relative = local
        .strip_prefix(data_dir)
        .with_context(|| format!("artifact {} is outside the data directory", local.display()))?;
    if store.is_in_place(data_dir) {
        return Ok(relative.to_path_buf());
    }
    let key = if kind == ArtifactKind::Checkpoint {
        let now_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(0);
        relative.join(format!("{checkpoint_label}-{now_ms}"))
    } else {
        relative.to_path_buf()
    };
    let mut pause = Duration::from_millis(250);
    let started = Instant::now();
    loop {
        match store.upload(&key, local).await {
            Ok(()) => return Ok(key),
            // An unreachable store may be a blip: as with the database, keep a finished
            // training for a while rather than fail it.
            Err(jobs::StoreError::Store(error)) if started.elapsed() < TRANSIENT_RETRY_FOR => {
                warn!(%error, ?pause, "artifact store unavailable; retrying");
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(Duration::from_secs(4));
            }
            Err(error) => {
                return Err(error)
                    .with_context(|| format!("uploading {} to {}", local.display(), store.url()));
            }
        }
    }
}

/// Publishes a saved checkpoint and records it in the database (the pointer a resuming worker
/// follows). True when the lease was lost: the caller stops the job.
fn record_checkpoint(
    queue: &Queue,
    handle: &Handle,
    store: &ArtifactStore,
    data_dir: &Path,
    lease: &Lease,
    checkpoint_dir: &Path,
    steps_done: usize,
) -> bool {
    let published = handle.block_on(publish(
        store,
        data_dir,
        ArtifactKind::Checkpoint,
        checkpoint_dir,
        &steps_done.to_string(),
    ));
    let relative = match published {
        Ok(relative) => relative,
        Err(error) => {
            warn!(error = %format!("{error:#}"), "checkpoint not published: not recorded");
            return false;
        }
    };
    match handle.block_on(queue.add_artifact(lease, ArtifactKind::Checkpoint, &relative)) {
        Ok(()) => false,
        Err(QueueError::LeaseLost { .. }) => true,
        Err(error) => {
            warn!(%error, "could not record the checkpoint; the files stay on disk");
            false
        }
    }
}

/// Opens the queue of a data directory with this worker's lease and backoff.
pub async fn open_queue(config: &WorkerConfig) -> Result<Queue> {
    std::fs::create_dir_all(&config.data_dir)
        .with_context(|| format!("creating {}", config.data_dir.display()))?;
    let options = QueueOptions {
        lease_s: config.lease.as_secs_f64(),
        backoff_base_s: config.retry_backoff.as_secs_f64(),
        ..QueueOptions::default()
    };
    let url = config
        .database_url
        .clone()
        .unwrap_or_else(|| jobs::DatabaseUrl::default_for(&config.data_dir));
    Queue::connect(&url, options)
        .await
        .with_context(|| format!("opening the job queue {}", url.redacted()))
}

/// Opens the artifact store (`file://<data_dir>/artifacts` by default) and makes one request to
/// it, so that an unreachable server or a missing bucket stops the worker at start.
pub async fn open_store(config: &WorkerConfig) -> Result<ArtifactStore> {
    let url = config
        .artifact_store
        .clone()
        .unwrap_or_else(|| jobs::StoreUrl::default_for(&config.data_dir));
    let store =
        ArtifactStore::open(&url).with_context(|| format!("opening the artifact store {url}"))?;
    store
        .check()
        .await
        .with_context(|| format!("reaching the artifact store {url}"))?;
    Ok(store)
}

/// Runs the worker until `shutdown` turns true. A job in progress at shutdown is checkpointed
/// and given back to the queue, so another worker resumes it.
pub async fn run_worker(config: WorkerConfig, shutdown: watch::Receiver<bool>) -> Result<()> {
    let queue = open_queue(&config).await?;
    let store = open_store(&config).await?;
    // On PostgreSQL an idle worker is woken by the enqueue itself; the poll stays as the
    // fallback (and is the only way on SQLite).
    let mut wake_ups = queue
        .wake_ups(jobs::WakeTopic::Jobs)
        .await
        .context("listening for new jobs")?;
    info!(worker = %config.worker_id, data_dir = %config.data_dir.display(),
        database = queue.backend().as_str(), artifact_store = %store.url(), "worker started");
    let mut shutdown_wait = shutdown.clone();
    while !*shutdown.borrow() {
        let claimed = match queue.claim(&config.worker_id).await {
            Ok(claimed) => claimed,
            Err(error) => {
                // A busy or briefly unavailable database is not fatal: try again shortly.
                warn!(%error, "claim failed; retrying");
                None
            }
        };
        match claimed {
            Some(job) => {
                let span = tracing::info_span!("job", job = job.id, attempt = job.attempt);
                process_job(&config, &queue, &store, job, &shutdown)
                    .instrument(span)
                    .await
            }
            None => {
                tokio::select! {
                    _ = wake_ups.wait(config.poll_interval) => {}
                    _ = shutdown_wait.changed() => {}
                }
            }
        }
    }
    info!(worker = %config.worker_id, "worker stopped");
    Ok(())
}

/// Flags the async side raises for the training thread, read between episodes.
#[derive(Debug, Default)]
struct JobFlags {
    cancel_requested: AtomicBool,
    lease_lost: AtomicBool,
}

/// How a training run on the blocking thread ended.
enum JobEnd {
    Finished(Vec<WrittenArtifact>),
    Cancelled,
    ShutDown,
    LeaseLost,
}

async fn process_job(
    config: &WorkerConfig,
    queue: &Queue,
    store: &ArtifactStore,
    job: ClaimedJob,
    shutdown: &watch::Receiver<bool>,
) {
    let lease = job.lease();
    info!(worker = %lease.worker_id, "claimed");

    let train_config = match convert(&job.spec) {
        Ok(mut c) => {
            c.torch_threads = config.torch_threads;
            c
        }
        Err(error) => {
            fail(queue, &lease, &format!("{error:#}")).await;
            return;
        }
    };

    let flags = Arc::new(JobFlags::default());
    let (done_tx, done_rx) = watch::channel(false);
    let heartbeat = tokio::spawn(heartbeat_loop(
        queue.clone(),
        lease.clone(),
        config.lease / 3,
        flags.clone(),
        done_rx,
    ));

    let context = JobContext {
        queue: queue.clone(),
        store: store.clone(),
        handle: Handle::current(),
        data_dir: config.data_dir.clone(),
        lease: lease.clone(),
        spec: job.spec.clone(),
        train_config,
        flags: flags.clone(),
        shutdown: shutdown.clone(),
        checkpoint_every: config.checkpoint_every,
        pretrained: config.pretrained.clone(),
    };
    let ended = tokio::task::spawn_blocking(move || train_job(context)).await;
    let _ = done_tx.send(true);
    let _ = heartbeat.await;

    let written = match ended {
        Ok(Ok(JobEnd::Finished(written))) => written,
        Ok(Ok(JobEnd::Cancelled)) => {
            info!("cancelled");
            report(
                retry_transient(|| queue.finish_cancelled(&lease)).await,
                "mark the job cancelled",
            );
            return;
        }
        Ok(Ok(JobEnd::ShutDown)) => {
            info!("shutting down: checkpointed, job given back");
            report(
                retry_transient(|| queue.release(&lease)).await,
                "give the job back",
            );
            return;
        }
        Ok(Ok(JobEnd::LeaseLost)) => {
            warn!("lease lost: the job is no longer ours; dropping this attempt");
            return;
        }
        Ok(Err(error)) => {
            fail(queue, &lease, &format!("{error:#}")).await;
            return;
        }
        Err(join_error) => {
            fail(
                queue,
                &lease,
                &format!("internal error in the worker: {join_error}"),
            )
            .await;
            return;
        }
    };
    // Uploads, then artifact rows, then the state: a reader that sees `succeeded` finds every
    // file, and a row never points at an object that is not there.
    for artifact in &written {
        let relative = match publish(
            store,
            &config.data_dir,
            artifact.kind,
            &artifact.path,
            "final",
        )
        .await
        {
            Ok(relative) => relative,
            Err(error) => {
                fail(queue, &lease, &format!("{error:#}")).await;
                return;
            }
        };
        if let Err(error) =
            retry_transient(|| queue.add_artifact(&lease, artifact.kind, &relative)).await
        {
            fail(
                queue,
                &lease,
                &format!("recording artifact {}: {error}", artifact.path.display()),
            )
            .await;
            return;
        }
    }
    match retry_transient(|| queue.finish_succeeded(&lease)).await {
        Ok(()) => info!("succeeded"),
        Err(error) => warn!(%error, "could not mark the job succeeded"),
    }
}

async fn fail(queue: &Queue, lease: &Lease, message: &str) {
    warn!(%message, "job failed");
    report(
        retry_transient(|| queue.finish_failed(lease, message)).await,
        "mark the job failed",
    );
}

/// Runs a final write of a job (its artifact rows, its end state) again while the database is
/// unreachable (a restart, a network blip), for up to [`TRANSIENT_RETRY_FOR`]: losing a finished
/// training to a two-second outage would cost the whole job. Fencing and refusals (`LeaseLost`,
/// `Invalid`, ...) are answers, not outages, and return at once.
async fn retry_transient<F, Fut>(mut write: F) -> Result<(), QueueError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<(), QueueError>>,
{
    let started = Instant::now();
    let mut pause = Duration::from_millis(250);
    loop {
        match write().await {
            Err(QueueError::Db(error)) if started.elapsed() < TRANSIENT_RETRY_FOR => {
                warn!(%error, ?pause, "database unavailable; retrying");
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(Duration::from_secs(4));
            }
            outcome => return outcome,
        }
    }
}

/// How long [`retry_transient`] keeps trying.
const TRANSIENT_RETRY_FOR: Duration = Duration::from_secs(30);

fn report(outcome: Result<(), QueueError>, what: &str) {
    match outcome {
        Ok(()) => {}
        Err(QueueError::LeaseLost { .. }) => warn!("could not {what}: the lease was lost"),
        Err(error) => warn!(%error, "could not {what}"),
    }
}

async fn heartbeat_loop(
    queue: Queue,
    lease: Lease,
    every: Duration,
    flags: Arc<JobFlags>,
    mut done: watch::Receiver<bool>,
) {
    loop {
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = done.changed() => return,
        }
        match queue.heartbeat(&lease).await {
            Ok(beat) => {
                if beat.cancel_requested {
                    flags.cancel_requested.store(true, Ordering::SeqCst);
                }
            }
            Err(QueueError::LeaseLost { .. }) => {
                flags.lease_lost.store(true, Ordering::SeqCst);
                return;
            }
            // A transient database error: the lease still has two thirds left, try again.
            Err(error) => warn!(%error, "heartbeat failed"),
        }
    }
}

/// Longest wait between two progress events that carry the latest deposit.
const LIVE_DEPOSIT_EVERY: Duration = Duration::from_secs(3);
/// Most points of a deposit sent with a progress event.
const LIVE_DEPOSIT_POINTS: usize = 300;

/// The (x, y) of at most `max_points` of `deposited` ([x, y, t, radius] rows), evenly spaced in
/// index and always keeping the first and the last.
fn thin_xy(deposited: &[[f64; 4]], max_points: usize) -> Vec<[f64; 2]> {
    let n = deposited.len();
    if n <= max_points || max_points < 2 {
        return deposited.iter().map(|p| [p[0], p[1]]).collect();
    }
    (0..max_points)
        .map(|i| {
            let p = deposited[i * (n - 1) / (max_points - 1)];
            [p[0], p[1]]
        })
        .collect()
}

/// The progress event of a zero-shot print: the first look's (`first`: the prints it was
/// chosen from, of all the choice's) or the whole choice's (`None`).
fn zero_shot_payload(
    zero_shot: &trainer::Rollout,
    env: &trainer::PrintingEnv,
    init: &trainer::InitReport,
    first: Option<(usize, usize)>,
    context: &ArtifactContext<'_>,
) -> serde_json::Value {
    let given = &env.config().target;
    let heading_rad = trainer::start_heading_rad(given);
    let gcode = match gcode_for(env.lead_in(), &zero_shot.nozzle, heading_rad, context) {
        Ok(g) => Some(g),
        Err(error) => {
            warn!(error = %format!("{error:#}"), "no G-code for the zero-shot path");
            None
        }
    };
    let start = env.target().point_at_m(0.0);
    let deposited: Vec<[f64; 2]> = thin_xy(&zero_shot.deposited, LIVE_DEPOSIT_POINTS)
        .into_iter()
        .map(|p| trainer::unplace_point(given, start, p))
        .collect();
    let m = &zero_shot.metrics;
    let (search, prints, of) = match first {
        Some((prints, of)) => ("first", prints, of),
        None => ("complete", 0, 0),
    };
    let mut payload = serde_json::json!({
        "episode": 0,
        "phase": "zero-shot",
        "zero_shot_search": search,
        "controller": zero_shot.name,
        "eval_composite_score_m": m.composite_score_m,
        "eval_mean_deviation_m": m.mean_deviation_m,
        "hausdorff_m": m.hausdorff_m,
        "curvature_error": m.curvature_error,
        "metrics": m,
        "print_time_s": zero_shot.print_time_s,
        "deposited_m": deposited,
        "deposited_from": "zero-shot",
        "gcode": gcode,
        "init": init,
    });
    if first.is_some() {
        payload["zero_shot_prints"] = prints.into();
        payload["zero_shot_prints_of"] = of.into();
    }
    payload
}

/// Record the progress event of `zero_shot` ([`zero_shot_payload`]); true when the lease was
/// lost.
fn send_zero_shot(
    queue: &Queue,
    handle: &Handle,
    lease: &Lease,
    total_steps: usize,
    zero_shot: &trainer::Rollout,
    payload: serde_json::Value,
) -> bool {
    let composite_mm = zero_shot.metrics.composite_score_m * 1e3;
    let search = payload["zero_shot_search"].clone();
    let progress = Progress {
        episode: 0,
        episodes: total_steps as u32,
        best_reward: None,
        payload,
    };
    match handle.block_on(queue.progress(lease, &progress)) {
        Ok(_) => {
            info!(composite_mm, %search, "zero-shot path of the pretrained writer sent");
            false
        }
        Err(QueueError::LeaseLost { .. }) => true,
        Err(error) => {
            warn!(%error, "could not record the zero-shot progress");
            false
        }
    }
}

/// Everything the training thread needs.
struct JobContext {
    queue: Queue,
    store: ArtifactStore,
    handle: Handle,
    data_dir: PathBuf,
    lease: Lease,
    spec: jobs::JobSpec,
    train_config: TrainConfig,
    flags: Arc<JobFlags>,
    shutdown: watch::Receiver<bool>,
    checkpoint_every: Duration,
    pretrained: Option<Arc<Writers>>,
}

/// The training itself, on a blocking thread.
fn train_job(context: JobContext) -> Result<JobEnd> {
    let JobContext {
        queue,
        store,
        handle,
        data_dir,
        lease,
        spec,
        train_config,
        flags,
        shutdown,
        checkpoint_every,
        pretrained,
    } = context;
    let pretrained = pretrained
        .as_deref()
        .and_then(|writers| writers.for_height(train_config.env.height_m));
    let dir = jobs::artifact_dir(&data_dir, lease.job_id, lease.attempt);
    let checkpoint_dir = dir.join(CHECKPOINT_DIR);
    let total_steps = train_config.total_steps();

    let resume_from = checkpoint_to_resume(&queue, &handle, &store, &data_dir, &lease);
    let normalised = spec
        .normalised()
        .map_err(|e| anyhow!("job spec field `{}`: {}", e.field, e.reason))?;
    // the artifacts' context: the zero-shot events' G-code and the final files
    let context = ArtifactContext {
        spec: &normalised,
        job_id: Some(lease.job_id.to_string()),
    };
    // The pretrained writer's first zero-shot print, seconds after the claim: the first event
    // the job page shows, with its metrics, deposit and G-code; the best of all the writer's
    // prints follows once they are made.
    let mut first_lease_lost = false;
    let mut send_first = |first: trainer::FirstZeroShot<'_>| {
        let payload = zero_shot_payload(
            first.rollout,
            first.env,
            first.init,
            Some((first.prints, first.of)),
            &context,
        );
        first_lease_lost |=
            send_zero_shot(&queue, &handle, &lease, total_steps, first.rollout, payload);
    };
    let mut trainer = match resume_from {
        Some(from) => {
            match Trainer::load_checkpoint_with_pretrained(train_config.clone(), &from, pretrained)
            {
                Ok(trainer) => {
                    info!(from = %from.display(), episodes_done = trainer.episodes_done(), "resumed from checkpoint");
                    trainer
                }
                Err(error) => {
                    warn!(%error, from = %from.display(), "checkpoint unusable; training from the start");
                    Trainer::with_pretrained_and_first_look(
                        train_config,
                        pretrained,
                        &mut send_first,
                    )
                    .context("setting up the training")?
                }
            }
        }
        None => Trainer::with_pretrained_and_first_look(train_config, pretrained, &mut send_first)
            .context("setting up the training")?,
    };
    if first_lease_lost {
        return Ok(JobEnd::LeaseLost);
    }

    // Saves a checkpoint and publishes and records it; true when the lease was lost.
    let save_and_record = |trainer: &Trainer, what: &'static str| -> Result<bool> {
        trainer.save_checkpoint(&checkpoint_dir).context(what)?;
        Ok(record_checkpoint(
            &queue,
            &handle,
            &store,
            &data_dir,
            &lease,
            &checkpoint_dir,
            trainer.steps_done(),
        ))
    };
    // The writer's zero-shot path, the best of all its prints (a resumed run sent it already).
    if trainer.steps_done() == 0
        && let Some(zero_shot) = trainer.zero_shot()
    {
        let payload = zero_shot_payload(zero_shot, trainer.env(), trainer.init(), None, &context);
        if send_zero_shot(&queue, &handle, &lease, total_steps, zero_shot, payload) {
            return Ok(JobEnd::LeaseLost);
        }
    }
    let mut last_checkpoint = Instant::now();
    let mut last_deposit_sent: Option<Instant> = None;
    while !trainer.is_done() {
        if flags.lease_lost.load(Ordering::SeqCst) {
            return Ok(JobEnd::LeaseLost);
        }
        if flags.cancel_requested.load(Ordering::SeqCst) {
            return Ok(JobEnd::Cancelled);
        }
        if *shutdown.borrow() {
            if save_and_record(&trainer, "saving the checkpoint at shutdown")? {
                return Ok(JobEnd::LeaseLost);
            }
            return Ok(JobEnd::ShutDown);
        }
        let report = trainer
            .run_episode()
            .with_context(|| format!("training step {}", trainer.steps_done() + 1))?;
        let mut payload =
            serde_json::to_value(&report).context("serialising the episode report")?;
        // The latest deposited pattern, for the job page's live overlay: after every evaluation
        // (the deterministic policy) and otherwise at most every few seconds (the training
        // episode's), thinned to a few hundred points so the events table stays small.
        let evaluated = report.eval_return.is_some();
        if evaluated || last_deposit_sent.is_none_or(|at| at.elapsed() >= LIVE_DEPOSIT_EVERY) {
            // In the target's own frame (as the job page previews it), not the simulator's.
            let given = &trainer.config().env.target;
            let start = trainer.env().target().point_at_m(0.0);
            let deposited: Vec<[f64; 2]> = thin_xy(
                &trainer.env().deposited_since_snapshot(),
                LIVE_DEPOSIT_POINTS,
            )
            .into_iter()
            .map(|p| trainer::unplace_point(given, start, p))
            .collect();
            payload["deposited_m"] = serde_json::json!(deposited);
            payload["deposited_from"] =
                serde_json::json!(if evaluated { "evaluation" } else { "training" });
            last_deposit_sent = Some(Instant::now());
        }
        let progress = Progress {
            episode: trainer.steps_done() as u32,
            episodes: total_steps as u32,
            best_reward: report.best_return.is_finite().then_some(report.best_return),
            payload,
        };
        // Progress renews the lease too and answers whether a cancel is pending, so a cancel
        // takes effect within one episode.
        match handle.block_on(queue.progress(&lease, &progress)) {
            Ok((_, beat)) => {
                if beat.cancel_requested {
                    flags.cancel_requested.store(true, Ordering::SeqCst);
                }
            }
            Err(QueueError::LeaseLost { .. }) => return Ok(JobEnd::LeaseLost),
            Err(error) => warn!(%error, "could not record progress"),
        }
        if last_checkpoint.elapsed() >= checkpoint_every {
            if save_and_record(&trainer, "saving a checkpoint")? {
                return Ok(JobEnd::LeaseLost);
            }
            last_checkpoint = Instant::now();
        }
    }
    if flags.cancel_requested.load(Ordering::SeqCst) {
        return Ok(JobEnd::Cancelled);
    }

    let outcome = trainer
        .finish()
        .context("evaluating the learned policy and the baselines")?;
    trainer
        .save_checkpoint(&checkpoint_dir)
        .context("saving the final checkpoint")?;
    let mut written = write_artifacts(&outcome, &context, &dir)?;
    written.push(WrittenArtifact {
        kind: ArtifactKind::Checkpoint,
        path: checkpoint_dir,
    });
    Ok(JobEnd::Finished(written))
}

#[cfg(test)]
mod tests {
    use super::thin_xy;

    fn rows(n: usize) -> Vec<[f64; 4]> {
        (0..n).map(|i| [i as f64, -(i as f64), 0.0, 1e-4]).collect()
    }

    #[test]
    fn a_short_deposit_is_sent_whole() {
        assert_eq!(
            thin_xy(&rows(5), 300),
            vec![
                [0.0, -0.0],
                [1.0, -1.0],
                [2.0, -2.0],
                [3.0, -3.0],
                [4.0, -4.0]
            ]
        );
    }

    #[test]
    fn a_long_deposit_is_thinned_keeping_both_ends_in_order() {
        let thinned = thin_xy(&rows(10_001), 300);
        assert_eq!(thinned.len(), 300);
        assert_eq!(thinned[0], [0.0, -0.0]);
        assert_eq!(thinned[299], [10_000.0, -10_000.0]);
        assert!(thinned.windows(2).all(|w| w[1][0] > w[0][0]));
    }
}
