//! `ros2 run phantom twin`.
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::twin_node::run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("twin: error: {}", phantom::error_text::anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}
