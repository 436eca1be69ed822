//! `phantom`: the command-line tool of the Phantom navigation stack.
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use phantom::error_text::anyhow_chain;
use phantom_tools::{
    bag_cmd, demo_cmd, doctor_cmd, figures_cmd, replay_cmd, self_check, sim_cmd, sysid_cmd,
    train_cmd,
};

/// Phantom: under-canopy navigation for small agricultural rovers.
#[derive(Debug, Parser)]
#[command(name = "phantom", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect MCAP bags.
    #[command(subcommand)]
    Bag(bag_cmd::BagCommand),
    /// Replays a bag through a node's pipeline on bag time; writes its outputs and a report.
    Replay(replay_cmd::ReplayArgs),
    /// Checks the built-in message types against their vendored definitions and round-trips a
    /// Livox cloud through CDR and the point view (no robot, no ROS install needed).
    SelfCheck,
    /// On the robot: checks topics (types, rates, stamps), clock, socket buffers, params and
    /// models; prints OK/WARN/FAIL per check and exits non-zero on any FAIL.
    Doctor(doctor_cmd::DoctorArgs),
    /// Runs the experts (NMPC, row change) in the twin and writes demonstration bags.
    Sim(sim_cmd::SimArgs),
    /// The main job on embedded defaults: drives the whole field in the twin through the field
    /// node's pipeline with the bundled models (rows and the turns between them), records the
    /// run, replays it bit for bit and writes the report.
    Demo(demo_cmd::DemoArgs),
    /// Trains the method (`stage1`, `stage2`): runs `phantom-train`, the workstation's
    /// training binary (`phantom train --help` prints its help).
    #[command(disable_help_flag = true)]
    Train {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Success and OOD-action rate of a model folder on held-out episodes in the twin: runs
    /// `phantom-train eval` (`phantom eval --help` prints its options).
    #[command(disable_help_flag = true)]
    Eval {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// The README's figures: `--write` reruns each figure's command and rewrites its block,
    /// `--check` reruns it at a small budget and fails on a block of another shape.
    Figures(figures_cmd::FiguresArgs),
    /// Fits the twin to bags of cmd_vel + odometry, finds missing effects, reports before/after.
    Sysid(sysid_cmd::SysidArgs),
}

/// `phantom-train`'s exit status, or the error of not running it.
fn passed_through(result: anyhow::Result<ExitCode>) -> ExitCode {
    result.unwrap_or_else(|e| {
        eprintln!("phantom: error: {}", anyhow_chain(&e));
        ExitCode::FAILURE
    })
}

/// A closed stdout (`phantom bag echo run.mcap | head`) ends the process quietly, as it ends any
/// Unix filter: Rust starts with SIGPIPE ignored, and every later `println!` would then panic
/// on the EPIPE.
fn restore_sigpipe() {
    // SAFETY: the first call in `main`, before any thread exists; SIG_DFL is a valid
    // disposition for SIGPIPE.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    restore_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bag(cmd) => bag_cmd::run(cmd),
        Command::Replay(args) => replay_cmd::run(args),
        Command::SelfCheck => self_check::run(),
        Command::Sysid(args) => sysid_cmd::run(args),
        Command::Doctor(args) => doctor_cmd::run(args),
        Command::Sim(args) => sim_cmd::run(args),
        Command::Demo(args) => demo_cmd::run(args),
        Command::Figures(args) => figures_cmd::run(args),
        Command::Train { args } => return passed_through(train_cmd::run(None, &args)),
        Command::Eval { args } => return passed_through(train_cmd::run(Some("eval"), &args)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phantom: error: {}", anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}
