//! `phantom train …` and `phantom eval …`: run by `phantom-train`, the learning pipeline's own
//! binary, which the robot's package does not contain (it would link all of training, and
//! candle with it, into every robot build).
//!
//! `phantom-train` is looked up as `$PHANTOM_TRAIN` (a path), then next to this executable
//! (an install prefix's `lib/phantom/`, or cargo's `target/<profile>/`), then on `PATH`. Its
//! arguments, output and exit status are passed through unchanged.
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{bail, Context as _};

/// The training binary's name.
pub const TRAIN_EXE: &str = "phantom-train";

/// Where `phantom-train` is, or why it is not found.
pub fn locate() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("PHANTOM_TRAIN") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        bail!("PHANTOM_TRAIN is {}, which is not a file", p.display());
    }
    let beside = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.canonicalize().ok())
        .and_then(|exe| exe.parent().map(|d| d.join(TRAIN_EXE)));
    if let Some(p) = beside.as_deref().filter(|p| p.is_file()) {
        return Ok(p.to_path_buf());
    }
    if let Some(p) = std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|d| d.join(TRAIN_EXE))
        .find(|p| p.is_file())
    {
        return Ok(p);
    }
    bail!(
        "training is not installed here: {TRAIN_EXE} is neither next to this executable{} nor \
         on PATH (the robot's package does not train). On a workstation: `cargo build --release \
         -p phantom_train` (then target/release/{TRAIN_EXE}), or deploy/install.sh PREFIX, \
         which installs it with the nodes on x86-64",
        beside
            .as_deref()
            .and_then(Path::parent)
            .map(|d| format!(" ({})", d.display()))
            .unwrap_or_default()
    )
}

/// Runs `phantom-train [subcommand] <args…>` and returns its exit status.
pub fn run(subcommand: Option<&str>, args: &[OsString]) -> anyhow::Result<ExitCode> {
    let exe = locate()?;
    let status = Command::new(&exe)
        .args(subcommand)
        .args(args)
        .status()
        .with_context(|| format!("running {}", exe.display()))?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(c) => ExitCode::from(u8::try_from(c).unwrap_or(1)),
        // Killed by a signal: say so, as a shell would.
        None => {
            eprintln!("phantom: {} ended by a signal ({status})", exe.display());
            ExitCode::FAILURE
        }
    })
}
