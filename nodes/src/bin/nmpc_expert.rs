//! `ros2 run phantom nmpc_expert`.
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("nmpc_expert", std::env::args().skip(1).collect())
}
