//! `phantom train stage1|stage2` and `phantom eval`: thin wrappers over `phantom_train`.
use clap::Subcommand;

/// Training commands.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Stage I: LPC / VQ-LPC controller from demonstration bags (decoder.onnx + controller.json).
    Stage1(phantom_train::stage1::Stage1Args),
    /// Stage II: PPO on a task with the frozen decoder as the action space (or --direct).
    Stage2(phantom_train::ppo::Stage2Args),
}

/// Runs a training command.
pub fn run(cmd: TrainCommand) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Stage1(args) => phantom_train::stage1::run(&args).map(|_| ()),
        TrainCommand::Stage2(args) => phantom_train::ppo::run(&args).map(|_| ()),
    }
}

/// Runs `phantom eval`.
pub fn eval(args: phantom_train::eval::EvalArgs) -> anyhow::Result<()> {
    phantom_train::eval::run(&args).map(|_| ())
}
