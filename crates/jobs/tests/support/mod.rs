//! Real databases for the queue tests, on both backends: a SQLite file in a temporary folder, or
//! a schema of its own on a throw-away PostgreSQL server (`scripts/pg-throwaway`, started once per
//! test process unless `ROPETRICK_TEST_PG` names a running one, as `./scripts/test` does). A
//! missing PostgreSQL is a failure with a message, never a skip. Shared by the `jobs`, `server`
//! and end-to-end tests (`#[path]`).
#![allow(dead_code, unused_macros)]

use std::process::Command;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};

use jobs::{DatabaseUrl, Queue, QueueOptions};
use sqlx::Connection;

/// A fresh, empty queue database of one backend.
pub struct TestDb {
    /// Where it is.
    pub url: DatabaseUrl,
    /// The folder of a SQLite file (deleted on drop).
    pub dir: Option<tempfile::TempDir>,
}

impl TestDb {
    /// A SQLite file in a new temporary folder.
    pub fn sqlite() -> Self {
        let dir = tempfile::tempdir().expect("a temporary folder");
        Self {
            url: DatabaseUrl::Sqlite(dir.path().join("jobs.db")),
            dir: Some(dir),
        }
    }

    /// A new schema on the test PostgreSQL server (its `search_path` in the URL, so every
    /// connection of every process given the URL sees only it).
    pub async fn postgres() -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let schema = format!(
            "t{}_{}_{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos())
        );
        let server = pg_server_url();
        let mut conn = sqlx::PgConnection::connect(server)
            .await
            .unwrap_or_else(|e| panic!("connecting to the test PostgreSQL at {server}: {e}"));
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {schema}")))
            .execute(&mut conn)
            .await
            .expect("creating the test schema");
        conn.close().await.ok();
        let sep = if server.contains('?') { '&' } else { '?' };
        Self {
            url: DatabaseUrl::Postgres(format!("{server}{sep}options[search_path]={schema}")),
            dir: None,
        }
    }

    /// Opens the queue (applying the migrations).
    pub async fn open(&self, opts: QueueOptions) -> Queue {
        Queue::connect(&self.url, opts)
            .await
            .unwrap_or_else(|e| panic!("opening {}: {e}", self.url.redacted()))
    }

    /// The URL as `--database-url` takes it.
    pub fn url_arg(&self) -> String {
        self.url.to_url()
    }
}

/// The test PostgreSQL server: `ROPETRICK_TEST_PG`, or one started for this process.
pub fn pg_server_url() -> &'static str {
    static URL: OnceLock<String> = OnceLock::new();
    URL.get_or_init(|| {
        if let Ok(url) = std::env::var("ROPETRICK_TEST_PG")
            && !url.is_empty()
        {
            return url;
        }
        start_pg_server(false).0
    })
}

/// Starts a throw-away PostgreSQL server that lives as long as this process; returns its URL
/// and data directory. `durable` keeps PostgreSQL's default fsync settings.
pub fn start_pg_server(durable: bool) -> (String, String) {
    // The repository root is an ancestor of every crate using this file.
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .map(|dir| dir.join("scripts/pg-throwaway"))
        .find(|path| path.is_file())
        .expect("scripts/pg-throwaway in an ancestor of the crate");
    let script = script.display();
    let mut cmd = Command::new("bash");
    cmd.arg(script.to_string())
        .arg(std::process::id().to_string());
    if durable {
        cmd.arg("--durable");
    }
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("running {script}: {e}"));
    assert!(
        out.status.success(),
        "the PostgreSQL tests need a PostgreSQL server, and starting one failed ({script}):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let mut lines = stdout.lines();
    let url = lines.next().expect("the server URL").to_string();
    let data = lines.next().expect("the data directory").to_string();
    (url, data)
}

/// Restarts the throw-away server whose data directory is `data_dir` (`pg_ctl restart -m fast`,
/// which disconnects every client), waiting until it accepts connections again.
pub fn restart_pg_server(data_dir: &str) {
    let bin = std::fs::read_dir("/usr/lib/postgresql")
        .ok()
        .and_then(|dirs| {
            let mut versions: Vec<_> = dirs.flatten().map(|d| d.path().join("bin")).collect();
            versions.sort();
            versions.pop()
        })
        .map(|bin| bin.join("pg_ctl"))
        .expect("PostgreSQL's pg_ctl under /usr/lib/postgresql");
    let root = nix_is_root();
    let mut cmd = if root {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(&bin);
        c
    } else {
        Command::new(&bin)
    };
    // The server's log stays in its folder (without -l the new server would log to our stderr).
    let log = std::path::Path::new(data_dir).with_file_name("server.log");
    let status = cmd
        .args(["-D", data_dir, "-m", "fast", "-w", "-s", "-l"])
        .arg(&log)
        .arg("restart")
        .status()
        .expect("running pg_ctl restart");
    assert!(status.success(), "pg_ctl restart failed");
}

fn nix_is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// The test S3-compatible server's endpoint: `ROPETRICK_TEST_S3`, or one started for this
/// process (`scripts/s3-throwaway`, moto). A missing server is a failure, never a skip.
pub fn s3_endpoint() -> &'static str {
    static URL: OnceLock<String> = OnceLock::new();
    URL.get_or_init(|| {
        if let Ok(url) = std::env::var("ROPETRICK_TEST_S3")
            && !url.is_empty()
        {
            return url;
        }
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .map(|dir| dir.join("scripts/s3-throwaway"))
            .find(|path| path.is_file())
            .expect("scripts/s3-throwaway in an ancestor of the crate");
        let out = Command::new("bash")
            .arg(&script)
            .arg(std::process::id().to_string())
            .output()
            .unwrap_or_else(|e| panic!("running {}: {e}", script.display()));
        assert!(
            out.status.success(),
            "the object-store tests need an S3-compatible server, and starting one failed ({}):\n{}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .next()
            .expect("the server URL")
            .to_string()
    })
}

/// The `AWS_*` settings that reach the test S3 server (for `ArtifactStore::open_with`, and as
/// the environment of a server or worker process).
pub fn s3_settings() -> Vec<(String, String)> {
    [
        ("AWS_ENDPOINT_URL", s3_endpoint()),
        ("AWS_ALLOW_HTTP", "true"),
        ("AWS_ACCESS_KEY_ID", "ropetrick-test"),
        ("AWS_SECRET_ACCESS_KEY", "ropetrick-test-secret"),
        ("AWS_DEFAULT_REGION", "us-east-1"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

/// A fresh, empty prefix of the test bucket (`s3://ropetrick-test/<unique>`).
pub fn s3_store_url() -> jobs::StoreUrl {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    jobs::StoreUrl::S3 {
        bucket: "ropetrick-test".into(),
        prefix: format!(
            "t{}-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos())
        ),
    }
}

/// Writes each listed test twice, `sqlite::NAME` and `postgres::NAME`, each calling
/// `NAME(TestDb)` with a fresh database of its backend: one body, both backends.
macro_rules! on_both_backends {
    ($($(#[$attr:meta])* $name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                $(#[$attr])*
                async fn $name() {
                    super::$name(crate::support::TestDb::sqlite()).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                $(#[$attr])*
                async fn $name() {
                    super::$name(crate::support::TestDb::postgres().await).await
                }
            )*
        }
    };
}
