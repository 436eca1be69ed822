//! `ros2 run phantom field`: whole-field autonomy (row → row change → next row, serpentine).
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("field", std::env::args().skip(1).collect())
}
