//! `ropetrick-learn`: the learning commands, `train`, `pretrain` and `worker`, in the only executable that
//! links libtorch. Users run them as `ropetrick train` and `ropetrick worker`, which hand over
//! to this binary (it sits beside `ropetrick`), so the HTTP server and the other commands start
//! without loading libtorch (ARCHITECTURE.md, "Two executables").

mod pretrain;
mod train;
mod worker_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The learning half of ropetrick (run through `ropetrick train` and `ropetrick worker`).
#[derive(Debug, Parser)]
#[command(name = "ropetrick", bin_name = "ropetrick", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One worker process against the data directory's database.
    Worker(worker_cmd::WorkerArgs),
    /// Train one job spec offline, writing the same artifacts a job writes.
    Train(train::TrainArgs),
    /// Train the pretrained generalist on the curve distribution; write its weights.
    Pretrain(pretrain::PretrainArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let outcome = match cli.command {
        Command::Worker(args) => worker_cmd::run(args),
        Command::Train(args) => train::run(args),
        Command::Pretrain(args) => pretrain::run(args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("ropetrick: error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logs go to stderr (stdout stays free for data); `RUST_LOG` overrides the default level.
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_is_well_formed() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
