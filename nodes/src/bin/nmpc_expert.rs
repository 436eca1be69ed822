//! `ros2 run phantom nmpc_expert`.
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::nmpc_expert_node::run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "nmpc_expert: error: {}",
                phantom::error_text::anyhow_chain(&e)
            );
            ExitCode::FAILURE
        }
    }
}
