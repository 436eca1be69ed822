//! `ros2 run phantom waypoint`: waypoint following with the exported policy.
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("waypoint", std::env::args().skip(1).collect())
}
