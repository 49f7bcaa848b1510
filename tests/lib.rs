//! End-to-end test helpers: the real `ropetrick` binary (built once by cargo), a real server
//! with real worker processes on a real queue database (a SQLite file in a temporary
//! directory, or a schema of its own on a throw-away PostgreSQL server: [`Service::start_on`]),
//! and real HTTP.
//! Every process a test starts is stopped when its handle drops, so a failing test leaves
//! nothing running.

use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::{Value, json};

pub use jobs::{Backend, DatabaseUrl, StoreUrl};

/// The real databases of the queue tests (shared with `crates/jobs/tests`).
#[path = "../crates/jobs/tests/support/mod.rs"]
pub mod databases;

/// Writes each listed scenario twice, `sqlite::NAME` and `postgres::NAME`, each calling
/// `NAME(Backend)`: one body, both queue backends.
#[macro_export]
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[test]
                fn $name() {
                    super::$name($crate::Backend::Sqlite)
                }
            )*
        }
        mod postgres {
            $(
                #[test]
                fn $name() {
                    super::$name($crate::Backend::Postgres)
                }
            )*
        }
    };
}

/// Where a scenario's processes keep what they share.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setup {
    /// One data directory: the SQLite file and the artifacts in it.
    Sqlite,
    /// One data directory for the artifacts, the queue on PostgreSQL.
    Postgres,
    /// Many hosts on one machine: the queue on PostgreSQL, the artifacts in an S3 bucket
    /// (moto), the API node (`serve --workers 0`) and every worker on a data directory of its
    /// own, sharing nothing but the two URLs.
    MultiHost,
}

/// Writes each listed scenario three times, `sqlite::NAME`, `postgres::NAME` and
/// `multi_host::NAME`, each calling `NAME(Setup)`.
#[macro_export]
macro_rules! on_every_setup {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[test]
                fn $name() {
                    super::$name($crate::Setup::Sqlite)
                }
            )*
        }
        mod postgres {
            $(
                #[test]
                fn $name() {
                    super::$name($crate::Setup::Postgres)
                }
            )*
        }
        mod multi_host {
            $(
                #[test]
                fn $name() {
                    super::$name($crate::Setup::MultiHost)
                }
            )*
        }
    };
}

/// The `ropetrick` executable, built by cargo once per test binary together with the
/// `ropetrick-learn` beside it that `train`, `worker` and `serve --workers` run
/// (`ROPETRICK_BIN`, and then `ROPETRICK_LEARN`, override).
pub fn ropetrick_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Some(path) = std::env::var_os("ROPETRICK_BIN") {
            return PathBuf::from(path);
        }
        let build = |package: &str, manifest: &str| {
            let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join(manifest);
            escargot::CargoBuild::new()
                .manifest_path(manifest)
                .package(package)
                .bin(package)
                .run()
                .unwrap_or_else(|e| panic!("building the {package} binary: {e}"))
                .path()
                .to_path_buf()
        };
        let learn = build("ropetrick-learn", "../learn/Cargo.toml");
        let bin = build("ropetrick", "../cli/Cargo.toml");
        assert_eq!(
            learn.parent(),
            bin.parent(),
            "ropetrick finds ropetrick-learn beside itself"
        );
        bin
    })
}

/// The scenarios share 2 cores: run one at a time even when the harness runs tests in parallel.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Runs `ropetrick ARGS` to completion and returns its output.
pub fn ropetrick(args: &[&str]) -> Output {
    Command::new(ropetrick_bin())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("running ropetrick")
}

/// A port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Worker settings that keep the scenarios short: a 3 s lease (a killed worker's job is
/// reclaimed within seconds), a checkpoint every second, quick polling, one torch thread.
pub const FAST_WORKER_ARGS: [&str; 5] = [
    "--lease-s=3",
    "--retry-backoff-s=0.5",
    "--checkpoint-every-s=1",
    "--poll-ms=100",
    "--torch-threads=1",
];

/// A child process that is SIGTERMed (then SIGKILLed) when dropped.
pub struct Process {
    child: Option<Child>,
    /// What it is, for messages.
    pub name: String,
}

impl Process {
    /// Starts `ropetrick ARGS`, logs to `log` (stdout and stderr).
    pub fn start(name: &str, args: &[String], log: &Path) -> Result<Self> {
        Self::start_with_env(name, args, &[], log)
    }

    /// The same with these environment variables added.
    pub fn start_with_env(
        name: &str,
        args: &[String],
        env: &[(String, String)],
        log: &Path,
    ) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .with_context(|| format!("opening {}", log.display()))?;
        let child = Command::new(ropetrick_bin())
            .args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .with_context(|| format!("starting {name}"))?;
        Ok(Self {
            child: Some(child),
            name: name.to_string(),
        })
    }

    /// Its process id.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map(|c| c.id() as i32).unwrap_or(0)
    }

    /// SIGKILL and reap: the process gets no chance to clean up.
    pub fn kill9(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// SIGTERM, then wait up to `grace` for it to exit (SIGKILL after that). Its exit success.
    pub fn terminate(&mut self, grace: Duration) -> bool {
        let Some(mut child) = self.child.take() else {
            return false;
        };
        let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = child.try_wait() {
                return status.success();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = child.kill();
        let _ = child.wait();
        false
    }

    /// Whether it is still running.
    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(child) => matches!(child.try_wait(), Ok(None)),
            None => false,
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.terminate(Duration::from_secs(20));
    }
}

/// A data directory with a `ropetrick serve` on it, and an HTTP client.
pub struct Service {
    /// The temporary data directory (database, artifacts, logs).
    pub dir: tempfile::TempDir,
    /// Where the server listens.
    pub addr: SocketAddr,
    /// The `ropetrick serve` process.
    pub server: Option<Process>,
    /// A blocking HTTP client.
    pub http: reqwest::blocking::Client,
    /// The queue database every process of the service is given (`--database-url`).
    pub database: DatabaseUrl,
    /// The worker settings given to `serve` and every worker ([`FAST_WORKER_ARGS`] by default).
    pub worker_args: Vec<String>,
    /// The artifact store every process is given (`--artifact-store`); `None`: the data
    /// directory's `artifacts/`.
    pub store: Option<StoreUrl>,
    /// Environment of every process (the S3 endpoint and credentials).
    pub process_env: Vec<(String, String)>,
    /// Whether each worker gets a data directory of its own (a host of its own).
    pub separate_hosts: bool,
    /// The workers' own data directories, when [`Service::separate_hosts`].
    pub host_dirs: Mutex<Vec<tempfile::TempDir>>,
    /// Workers started with the service on hosts of their own ([`Setup::MultiHost`]).
    pub hosts: Vec<Process>,
}

impl Service {
    /// A fresh data directory and a `ropetrick serve --workers N` on a free port, on SQLite.
    pub fn start(workers: usize) -> Result<Self> {
        Self::start_on(Backend::Sqlite, workers)
    }

    /// The same on either backend: the data directory's SQLite file, or a fresh schema on the
    /// test PostgreSQL server.
    pub fn start_on(backend: Backend, workers: usize) -> Result<Self> {
        let database = match backend {
            Backend::Sqlite => None,
            Backend::Postgres => Some(
                tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()?
                    .block_on(databases::TestDb::postgres())
                    .url,
            ),
        };
        Self::start_with(
            database,
            workers,
            FAST_WORKER_ARGS.map(String::from).to_vec(),
        )
    }

    /// A service in one of the [`Setup`]s with `workers` workers: supervised by `serve` on
    /// one host, or (multi-host) separate `ropetrick worker` processes on their own data
    /// directories beside an API node that runs none.
    pub fn start_setup(setup: Setup, workers: usize) -> Result<Self> {
        match setup {
            Setup::Sqlite => Self::start_on(Backend::Sqlite, workers),
            Setup::Postgres => Self::start_on(Backend::Postgres, workers),
            Setup::MultiHost => {
                let database = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()?
                    .block_on(databases::TestDb::postgres())
                    .url;
                let mut service =
                    Self::prepare(database, FAST_WORKER_ARGS.map(String::from).to_vec())?;
                service.store = Some(databases::s3_store_url());
                service.process_env = databases::s3_settings();
                service.separate_hosts = true;
                service.start_server(0)?;
                for index in 0..workers {
                    let worker = service.start_worker(&format!("host-{index}"))?;
                    service.hosts.push(worker);
                }
                Ok(service)
            }
        }
    }

    /// On `database` (`None`: the data directory's SQLite file) with these worker settings.
    pub fn start_with(
        database: Option<DatabaseUrl>,
        workers: usize,
        worker_args: Vec<String>,
    ) -> Result<Self> {
        Self::start_with_store(database, None, workers, worker_args)
    }

    /// The same with the artifacts in `store` (`Some`: a fresh prefix of the test S3 bucket).
    pub fn start_with_store(
        database: Option<DatabaseUrl>,
        store: Option<StoreUrl>,
        workers: usize,
        worker_args: Vec<String>,
    ) -> Result<Self> {
        let dir = tempfile::tempdir()?;
        let database = database.unwrap_or_else(|| DatabaseUrl::default_for(dir.path()));
        let mut service = Self::prepare(database, worker_args)?;
        service.dir = dir;
        if store.is_some() {
            service.process_env = databases::s3_settings();
        }
        service.store = store;
        service.start_server(workers)?;
        Ok(service)
    }

    /// The service's parts, no process started yet.
    fn prepare(database: DatabaseUrl, worker_args: Vec<String>) -> Result<Self> {
        let addr: SocketAddr = format!("127.0.0.1:{}", free_port()).parse()?;
        let http = reqwest::blocking::Client::builder()
            .timeout(Duration::from_secs(30))
            .build()?;
        Ok(Self {
            dir: tempfile::tempdir()?,
            addr,
            server: None,
            http,
            database,
            worker_args,
            store: None,
            process_env: Vec::new(),
            separate_hosts: false,
            host_dirs: Mutex::new(Vec::new()),
            hosts: Vec::new(),
        })
    }

    /// Every file under the data directory's `artifacts/` (what an API node holds itself).
    pub fn local_artifact_files(&self) -> Vec<PathBuf> {
        let mut found = Vec::new();
        let mut pending = vec![self.data_dir().join("artifacts")];
        while let Some(dir) = pending.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    pending.push(path);
                } else {
                    found.push(path);
                }
            }
        }
        found
    }

    /// The data directory.
    pub fn data_dir(&self) -> &Path {
        self.dir.path()
    }

    /// The log file every process of this service writes to.
    pub fn log_path(&self) -> PathBuf {
        self.dir.path().join("test.log")
    }

    /// The last lines of the log, for assertion messages.
    pub fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(self.log_path()).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(60)..].join("\n")
    }

    /// (Re)starts `ropetrick serve` on the same address and data directory; waits for /readyz.
    pub fn start_server(&mut self, workers: usize) -> Result<()> {
        let mut args = vec![
            "serve".to_string(),
            format!("--bind={}", self.addr),
            format!("--data-dir={}", self.data_dir().display()),
            format!("--workers={workers}"),
            format!("--database-url={}", self.database.to_url()),
        ];
        if let Some(store) = &self.store {
            args.push(format!("--artifact-store={store}"));
        }
        args.extend(self.worker_args.iter().cloned());
        self.server = Some(Process::start_with_env(
            "ropetrick serve",
            &args,
            &self.process_env,
            &self.log_path(),
        )?);
        self.wait_ready(Duration::from_secs(60))
    }

    /// Starts a separate `ropetrick worker`: on this data directory, or (with
    /// [`Service::separate_hosts`]) on a new one of its own.
    pub fn start_worker(&self, name: &str) -> Result<Process> {
        let data_dir = if self.separate_hosts {
            let host = tempfile::tempdir()?;
            let path = host.path().to_path_buf();
            self.host_dirs
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(host);
            path
        } else {
            self.data_dir().to_path_buf()
        };
        let mut args = vec![
            "worker".to_string(),
            format!("--data-dir={}", data_dir.display()),
            format!("--worker-id={name}"),
            format!("--database-url={}", self.database.to_url()),
        ];
        if let Some(store) = &self.store {
            args.push(format!("--artifact-store={store}"));
        }
        args.extend(self.worker_args.iter().cloned());
        Process::start_with_env(name, &args, &self.process_env, &self.log_path())
    }

    fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(response) = self.http.get(self.url("/readyz")).send()
                && response.status().is_success()
            {
                return Ok(());
            }
            if let Some(server) = self.server.as_mut()
                && !server.is_running()
            {
                bail!("the server exited at start:\n{}", self.log_tail());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        bail!(
            "the server was not ready in {timeout:?}:\n{}",
            self.log_tail()
        )
    }

    /// `http://ADDR{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// `POST /api/jobs` with a JSON spec; the new job's id.
    pub fn create_job(&self, spec: &Value) -> Result<String> {
        let response = self.http.post(self.url("/api/jobs")).json(spec).send()?;
        job_id_from_created(response)
    }

    /// `POST /api/jobs` as multipart: a `target` file part (SVG) and a `spec` JSON part.
    pub fn create_job_multipart(&self, svg: &str, spec: &Value) -> Result<String> {
        let form = reqwest::blocking::multipart::Form::new()
            .part(
                "target",
                reqwest::blocking::multipart::Part::text(svg.to_string())
                    .file_name("target.svg")
                    .mime_str("image/svg+xml")?,
            )
            .part(
                "spec",
                reqwest::blocking::multipart::Part::text(spec.to_string())
                    .mime_str("application/json")?,
            );
        let response = self
            .http
            .post(self.url("/api/jobs"))
            .multipart(form)
            .send()?;
        job_id_from_created(response)
    }

    /// `GET /api/jobs/{id}` as JSON.
    pub fn job(&self, id: &str) -> Result<Value> {
        self.get_json(&format!("/api/jobs/{id}"))
    }

    /// `GET path` as JSON, failing on a non-2xx status.
    pub fn get_json(&self, path: &str) -> Result<Value> {
        let text = self.get_text(path)?;
        serde_json::from_str(&text).with_context(|| format!("GET {path}: not JSON: {text}"))
    }

    /// `GET path` as text; a non-success status is an error carrying the body.
    pub fn get_text(&self, path: &str) -> Result<String> {
        let response = self.http.get(self.url(path)).send()?;
        let status = response.status();
        let text = response.text()?;
        if !status.is_success() {
            bail!("GET {path}: {status}: {text}");
        }
        Ok(text)
    }

    /// `POST /api/jobs/{id}/cancel`.
    pub fn cancel(&self, id: &str) -> Result<()> {
        let response = self
            .http
            .post(self.url(&format!("/api/jobs/{id}/cancel")))
            .send()?;
        if !response.status().is_success() {
            bail!("cancel {id}: {}: {}", response.status(), response.text()?);
        }
        Ok(())
    }

    /// Polls the job until `done(job)` holds; the job at that moment.
    pub fn wait_for(
        &self,
        id: &str,
        timeout: Duration,
        what: &str,
        done: impl Fn(&Value) -> bool,
    ) -> Result<Value> {
        let deadline = Instant::now() + timeout;
        let mut last = Value::Null;
        while Instant::now() < deadline {
            if let Ok(job) = self.job(id) {
                if done(&job) {
                    return Ok(job);
                }
                last = job;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(anyhow!(
            "job {id}: not {what} after {timeout:?}; last seen: {last}\nlog:\n{}",
            self.log_tail()
        ))
    }

    /// Waits for a terminal state (succeeded, failed, cancelled); the job then.
    pub fn wait_terminal(&self, id: &str, timeout: Duration) -> Result<Value> {
        self.wait_for(id, timeout, "finished", |job| is_terminal(state(job)))
    }

    /// Every event of a job (progress and state), oldest first, read from the SSE stream up
    /// to the end of what is stored (the stream stays open on a live job, so this reads with
    /// a short idle timeout).
    pub fn events(&self, id: &str) -> Result<Vec<(String, Value)>> {
        let client = reqwest::blocking::Client::builder()
            .timeout(Duration::from_secs(3))
            .build()?;
        let response = client
            .get(self.url(&format!("/api/jobs/{id}/events")))
            .header("Accept", "text/event-stream")
            .send()?;
        // On a finished job the server closes the stream after the last event; on a live one
        // the client timeout ends the read, and what arrived so far is what we parse.
        let mut body = String::new();
        let mut reader = response;
        let _ = std::io::Read::read_to_string(&mut reader, &mut body);
        Ok(parse_sse(&body))
    }
}

/// The id of a job from a `201 Created` response.
fn job_id_from_created(response: reqwest::blocking::Response) -> Result<String> {
    let status = response.status();
    let text = response.text()?;
    if status.as_u16() != 201 {
        bail!("POST /api/jobs: expected 201, got {status}: {text}");
    }
    let job: Value = serde_json::from_str(&text)?;
    job_id(&job).ok_or_else(|| anyhow!("POST /api/jobs: no id in {text}"))
}

/// A job's id as a string (the API may give a number or a string).
pub fn job_id(job: &Value) -> Option<String> {
    match &job["id"] {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

/// A job's state.
pub fn state(job: &Value) -> &str {
    job["state"].as_str().unwrap_or("")
}

/// succeeded, failed or cancelled.
pub fn is_terminal(state: &str) -> bool {
    matches!(state, "succeeded" | "failed" | "cancelled")
}

/// `event:`/`data:` pairs of an SSE body.
pub fn parse_sse(body: &str) -> Vec<(String, Value)> {
    let mut events = Vec::new();
    for block in body.split("\n\n") {
        let mut name = String::from("message");
        let mut data = String::new();
        for line in block.lines() {
            if let Some(rest) = line.strip_prefix("event:") {
                name = rest.trim().to_string();
            } else if let Some(rest) = line.strip_prefix("data:") {
                if !data.is_empty() {
                    data.push('\n');
                }
                data.push_str(rest.strip_prefix(' ').unwrap_or(rest));
            }
        }
        if !data.is_empty() {
            let value = serde_json::from_str(&data).unwrap_or(Value::String(data));
            events.push((name, value));
        }
    }
    events
}

/// A job spec that trains for real but briefly: a 1 cm line, `episodes` whole-print episodes of
/// the paper's absolute action (no refine steps first, and episodes long enough that the
/// recovery tests can kill a worker mid-job), small replay and batch so that learning starts
/// within the budget.
pub fn short_spec(episodes: u32, seed: u64) -> Value {
    json!({
        "target": {"points_m": [[0.0, 0.0], [0.01, 0.0]]},
        "nozzle": {"height_m": 0.02, "min_height_m": 0.005, "max_height_m": 0.04},
        "training": {
            "action": "absolute",
            "episodes": episodes,
            "seed": seed,
            "batch_size": 16,
            "replay_start_size": 32,
            "replay_size": 4096,
            "hidden_layers": [32, 32],
            "eval_every": 0
        }
    })
}

/// A small SVG: a 1 cm wave, in millimetres.
pub const SMALL_SVG: &str = r#"<svg xmlns="http://www.w3.org/2000/svg" width="12mm" height="6mm" viewBox="0 0 12 6">
  <path d="M 1 3 C 3 0, 5 0, 6 3 S 9 6, 11 3" fill="none" stroke="black"/>
</svg>"#;

/// Every stored event of job `id`, oldest first, read straight from the database: the
/// ground truth the queue checks compare against.
pub fn stored_events(database: &DatabaseUrl, id: i64) -> Result<Vec<jobs::JobEvent>> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let queue = jobs::Queue::connect(database, jobs::QueueOptions::default()).await?;
        let mut all = Vec::new();
        let mut after = 0;
        loop {
            let page = queue.events_after(id, after, 1000).await?;
            let Some(last) = page.last() else { break };
            after = last.id;
            all.extend(page);
        }
        queue.close().await;
        Ok(all)
    })
}

/// Every artifact row of job `id`, oldest first, read straight from the database.
pub fn stored_artifacts(database: &DatabaseUrl, id: i64) -> Result<Vec<jobs::Artifact>> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let queue = jobs::Queue::connect(database, jobs::QueueOptions::default()).await?;
        let artifacts = queue.artifacts(id).await?;
        queue.close().await;
        Ok(artifacts)
    })
}

/// Every stored job, read straight from the database.
pub fn stored_jobs(database: &DatabaseUrl) -> Result<Vec<jobs::JobRecord>> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let queue = jobs::Queue::connect(database, jobs::QueueOptions::default()).await?;
        let mut all = Vec::new();
        let mut before_id = None;
        loop {
            let page = queue
                .list(&jobs::ListQuery {
                    state: None,
                    before_id,
                    limit: 500,
                })
                .await?;
            let Some(last) = page.last() else { break };
            before_id = Some(last.id);
            all.extend(page);
        }
        queue.close().await;
        Ok(all)
    })
}

/// The `(attempt, episode)` of each progress event, oldest first.
pub fn progress_episodes(events: &[jobs::JobEvent]) -> Vec<(u32, u64)> {
    events
        .iter()
        .filter(|e| e.kind == jobs::EventKind::Progress)
        .filter_map(|e| e.payload["episode"].as_u64().map(|ep| (e.attempt, ep)))
        .collect()
}

/// The states named by the state events, oldest first.
pub fn state_changes(events: &[jobs::JobEvent]) -> Vec<String> {
    events
        .iter()
        .filter(|e| e.kind == jobs::EventKind::State)
        .filter_map(|e| e.payload["state"].as_str().map(str::to_string))
        .collect()
}

/// Process ids whose parent is `pid` (from /proc).
pub fn child_pids(pid: i32) -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|child| {
            // /proc/<pid>/stat: "pid (comm) state ppid ..."; comm may hold spaces, so split
            // after the last ')'.
            std::fs::read_to_string(format!("/proc/{child}/stat"))
                .ok()
                .and_then(|stat| {
                    let rest = &stat[stat.rfind(')')? + 1..];
                    rest.split_whitespace().nth(1)?.parse::<i32>().ok()
                })
                == Some(pid)
        })
        .collect()
}

/// One G0/G1 move of a G-code program: its number and the literal X, Y, Z (mm) it names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GcodeMove {
    /// 0 or 1.
    pub g: u32,
    /// X target, mm.
    pub x_mm: Option<f64>,
    /// Y target, mm.
    pub y_mm: Option<f64>,
    /// Z target, mm.
    pub z_mm: Option<f64>,
}

/// Parses G-code strictly (the gcode crate, any diagnostic is an error) and returns its G0/G1
/// moves in order.
pub fn gcode_moves(text: &str) -> Result<Vec<GcodeMove>> {
    let program = gcode::parse(text).map_err(|d| anyhow!("G-code does not parse: {d:?}"))?;
    let mut moves = Vec::new();
    for block in &program.blocks {
        for code in &block.codes {
            let gcode::Code::General(general) = code else {
                continue;
            };
            let g = general.number.major();
            if g > 1 || general.number.minor().is_some() {
                continue;
            }
            let value = |letter: char| {
                general
                    .args
                    .iter()
                    .find_map(|a| match (&a.value, a.letter) {
                        (gcode::Value::Literal(v), l) if l.eq_ignore_ascii_case(&letter) => {
                            Some(*v as f64)
                        }
                        _ => None,
                    })
            };
            moves.push(GcodeMove {
                g,
                x_mm: value('X'),
                y_mm: value('Y'),
                z_mm: value('Z'),
            });
        }
    }
    Ok(moves)
}
