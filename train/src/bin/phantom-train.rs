//! `phantom-train`: Phantom's learning pipeline on a workstation: Stage I controllers from
//! demonstrations, Stage II PPO on a task, and held-out evaluation in the twin. The robot's
//! `phantom` runs it for `phantom train …` and `phantom eval …` where it is installed; the
//! robot's own build does not contain it.
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Phantom's training and evaluation (the robot's package does not contain it).
#[derive(Debug, Parser)]
#[command(name = "phantom-train", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Stage I: LPC / VQ-LPC controller from demonstration bags (decoder.onnx + controller.json).
    Stage1(phantom_train::stage1::Stage1Args),
    /// Stage II: PPO on a task with the frozen decoder as the action space (or --direct).
    Stage2(phantom_train::ppo::Stage2Args),
    /// Robots drawn from a task params file's randomization, one twin params file each (for
    /// `phantom sim --twin-params`: demonstrations across the robots Stage II trains on).
    Twins(phantom_train::twin_draws::TwinsArgs),
    /// Success and OOD-action rate of a model folder on held-out episodes in the twin.
    Eval(phantom_train::eval::EvalArgs),
    /// The row-perception backbone: a CNN on the grid regressing the rows (real + artificial
    /// scans), reported on the real validation split against the line fit.
    Perception(phantom_train::perception::train_cmd::PerceptionArgs),
    /// Labelled point plots (nn_lidar_perception's layout) → a labelled-scan file, split.
    PerceptionScans(phantom_train::perception::scans_cmd::PerceptionScansArgs),
    /// Steering agreement of a model and the heuristics on labelled scans (one table).
    PerceptionEval(phantom_train::perception::measure::PerceptionEvalArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Stage1(args) => phantom_train::stage1::run(&args).map(|_| ()),
        Command::Stage2(args) => phantom_train::ppo::run(&args).map(|_| ()),
        Command::Twins(args) => phantom_train::twin_draws::run(&args).map(|_| ()),
        Command::Eval(args) => phantom_train::eval::run(&args).map(|_| ()),
        Command::Perception(args) => phantom_train::perception::train_cmd::run(&args).map(|_| ()),
        Command::PerceptionScans(args) => {
            phantom_train::perception::scans_cmd::run(&args).map(|_| ())
        }
        Command::PerceptionEval(args) => phantom_train::perception::measure::run(&args).map(|_| ()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "phantom-train: error: {}",
                phantom_core::error_text::error_chain(e.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}
