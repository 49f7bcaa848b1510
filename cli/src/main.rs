//! `ropetrick`: the one user-facing command. Each subcommand lives in its own module; this file
//! parses the command line, sets up logging, runs the subcommand and turns any error into a
//! message on stderr and a non-zero exit status (never a panic). `train` and `worker` hand over
//! to `ropetrick-learn` ([`learn`]), and `study` runs it once per child, so this binary links no
//! libtorch.

mod io;
mod learn;
mod metrics_cmd;
mod serve;
mod simulate;
mod study_cmd;
mod target_cmd;

use std::ffi::OsString;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Learn to print a target curve with a coiling viscous thread.
#[derive(Debug, Parser)]
#[command(name = "ropetrick", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// HTTP API + frontend, and N supervised worker processes.
    Serve(serve::ServeArgs),
    /// One worker process against the data directory's database (runs `ropetrick-learn`).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Worker {
        /// The arguments of `ropetrick-learn worker` (`ropetrick worker --help` lists them).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<OsString>,
    },
    /// Run the simulator for a given nozzle motion; write JSON (and optionally SVG).
    Simulate(simulate::SimulateArgs),
    /// Train one job spec offline, writing the same artifacts a job writes (runs
    /// `ropetrick-learn`).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Train {
        /// The arguments of `ropetrick-learn train` (`ropetrick train --help` lists them).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<OsString>,
    },
    /// Train the pretrained generalist writer on the curve distribution and write its weights
    /// (runs `ropetrick-learn`).
    #[command(disable_help_flag = true, disable_version_flag = true)]
    Pretrain {
        /// The arguments of `ropetrick-learn pretrain` (`ropetrick pretrain --help` lists them).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<OsString>,
    },
    /// Train one base spec with one field varied (one child per value, through
    /// `ropetrick-learn`); write each child's artifacts and the study's summary.
    Study(study_cmd::StudyArgs),
    /// Compare a printed curve with a target; write the metrics JSON.
    Metrics(metrics_cmd::MetricsArgs),
    /// Read a target (SVG, points, preset); write it normalised with its size and warnings.
    Target(target_cmd::TargetArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let outcome = match cli.command {
        Command::Serve(args) => serve::run(args),
        Command::Worker { args } => learn::hand_over("worker", args),
        Command::Simulate(args) => simulate::run(args),
        Command::Train { args } => learn::hand_over("train", args),
        Command::Pretrain { args } => learn::hand_over("pretrain", args),
        Command::Study(args) => study_cmd::run(args),
        Command::Metrics(args) => metrics_cmd::run(args),
        Command::Target(args) => target_cmd::run(args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // `{:#}` prints the whole context chain on one line: "reading X: field y: reason".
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
