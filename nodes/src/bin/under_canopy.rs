//! `ros2 run phantom under_canopy`: the under-canopy navigation node.
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("under_canopy", std::env::args().skip(1).collect())
}
