//! `ros2 run phantom row_change`: the row-change node (same pipeline, row-change models).
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::grid_policy_node::run(
        phantom_policy::Task::ROW_CHANGE,
        "row_change",
        std::env::args().skip(1).collect(),
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "row_change: error: {}",
                phantom::error_text::anyhow_chain(&e)
            );
            ExitCode::FAILURE
        }
    }
}
