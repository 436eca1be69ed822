//! `ros2 run phantom field`: whole-field autonomy (row → row change → next row, serpentine).
use std::process::ExitCode;

fn main() -> ExitCode {
    match phantom::field_node::run(std::env::args().skip(1).collect()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("field: error: {}", phantom::error_text::anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}
