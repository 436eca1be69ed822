//! `ros2 run phantom waypoint`: waypoint following with the exported policy.
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::waypoint_node::run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("waypoint: error: {}", phantom::error_text::anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}
