//! `ropetrick-server`: the HTTP API alone, without worker processes (for API tests, fuzzing and
//! deployments whose workers run elsewhere). `ropetrick serve` is the usual entry point.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use tracing_subscriber::EnvFilter;

/// Command line of `ropetrick-server`.
#[derive(Debug, Parser)]
#[command(version, about = "ropetrick HTTP API server (no workers)")]
struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080", env = "ROPETRICK_BIND")]
    bind: SocketAddr,
    /// Data directory (database and artifacts).
    #[arg(long, default_value = "./ropetrick-data", env = "ROPETRICK_DATA_DIR")]
    data_dir: PathBuf,
    /// The job queue: sqlite://PATH or postgres://USER@HOST:PORT/DATABASE (default:
    /// sqlite://<data-dir>/ropetrick.db).
    #[arg(long, env = "ROPETRICK_DATABASE_URL", value_parser = parse_database_url)]
    database_url: Option<jobs::DatabaseUrl>,
    /// Where artifacts and checkpoints are published: file:///DIR or s3://BUCKET/PREFIX (S3
    /// endpoint and credentials from the AWS_* variables, e.g. AWS_ENDPOINT_URL for a local
    /// server). Default: file://<data-dir>/artifacts.
    #[arg(long, env = "ROPETRICK_ARTIFACT_STORE", value_parser = parse_artifact_store)]
    artifact_store: Option<jobs::StoreUrl>,
    /// Largest request body in bytes.
    #[arg(long, default_value_t = 10 * 1024 * 1024, env = "ROPETRICK_MAX_BODY_BYTES")]
    max_body_bytes: usize,
}

#[tokio::main]
async fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,tower_http=info".into()),
        )
        .init();
    let args = Args::parse();
    let mut config = server::ServerConfig::new(args.bind, args.data_dir);
    config.max_body_bytes = args.max_body_bytes;
    config.database_url = args.database_url;
    config.artifact_store = args.artifact_store;
    server::serve(config, server::shutdown_signal()).await
}

fn parse_database_url(s: &str) -> Result<jobs::DatabaseUrl, String> {
    s.parse().map_err(|e: jobs::QueueError| e.to_string())
}

fn parse_artifact_store(s: &str) -> Result<jobs::StoreUrl, String> {
    s.parse().map_err(|e: jobs::StoreError| e.to_string())
}
