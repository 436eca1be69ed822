//! `ros2 run phantom record`: record topics to an MCAP bag.
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::record_node::run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("record: error: {}", phantom::error_text::anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}
