//! `ros2 run phantom twin`.
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("twin", std::env::args().skip(1).collect())
}
