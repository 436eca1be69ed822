//! `ros2 run phantom under_canopy`: the under-canopy navigation node.
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::grid_policy_node::run(
        phantom_policy::Task::UNDER_CANOPY,
        "under_canopy",
        std::env::args().skip(1).collect(),
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "under_canopy: error: {}",
                phantom::error_text::anyhow_chain(&e)
            );
            ExitCode::FAILURE
        }
    }
}
