//! `ros2 run phantom row_change`: the row-change node (same pipeline, row-change models).
use std::process::ExitCode;

fn main() -> ExitCode {
    phantom::executables::main("row_change", std::env::args().skip(1).collect())
}
