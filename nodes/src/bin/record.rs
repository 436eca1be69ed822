//! `ros2 run phantom record`: record topics to an MCAP bag.
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("record", std::env::args().skip(1).collect())
}
