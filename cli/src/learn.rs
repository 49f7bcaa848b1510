//! The hand-over to `ropetrick-learn`, the executable that holds the learning commands (`train`,
//! `worker`) and links libtorch. Keeping libtorch out of this binary is what lets `ropetrick
//! serve`'s HTTP process and the non-learning commands start in milliseconds and a few MB
//! (ARCHITECTURE.md, "Two executables"). `ROPETRICK_LEARN` names the executable; by default it
//! is the `ropetrick-learn` beside this one (cargo and `./scripts/ropetrick` build both).

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};

/// The executable's file name.
pub const LEARN_EXE: &str = "ropetrick-learn";

/// Finds `ropetrick-learn`: `ROPETRICK_LEARN`, else beside the running executable.
pub fn executable() -> Result<PathBuf> {
    if let Some(path) = std::env::var_os("ROPETRICK_LEARN") {
        let path = PathBuf::from(path);
        if !path.is_file() {
            bail!("ROPETRICK_LEARN is {}, which is not a file", path.display());
        }
        return Ok(path);
    }
    let me = std::env::current_exe().context("finding the ropetrick executable")?;
    let beside = me.with_file_name(LEARN_EXE);
    if !beside.is_file() {
        bail!(
            "the learning commands (train, pretrain, worker) are in `{LEARN_EXE}`, which is not beside {}: \
             build it with `cargo build --release -p {LEARN_EXE}` (./scripts/ropetrick builds both), \
             or set ROPETRICK_LEARN to its path",
            me.display()
        );
    }
    Ok(beside)
}

/// Replaces this process with `ropetrick-learn SUBCOMMAND ARGS` (same pid, so signals and a
/// supervising parent see the learning process itself). Returns only on failure.
pub fn hand_over(subcommand: &str, args: Vec<OsString>) -> Result<()> {
    use std::os::unix::process::CommandExt;
    let exe = executable()?;
    let error = std::process::Command::new(&exe)
        .arg(subcommand)
        .args(args)
        .exec();
    Err(error).with_context(|| format!("starting {}", exe.display()))
}
