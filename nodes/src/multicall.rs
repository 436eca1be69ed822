//! `phantom_nodes`: every node in one program. Installed once with a link per node
//! (`lib/phantom/under_canopy` → `phantom_nodes`), it runs the node its link names; run as
//! itself, the node its first argument names (`phantom_nodes --list` prints them).
use std::io::Write as _;
use std::process::ExitCode;

use phantom::executables::{main as run_node, multicall, Multicall, NODES};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    match multicall(&args) {
        Multicall::Run(node, argv) => run_node(node, argv),
        Multicall::List => {
            // A closed pipe (`| head`) ends the listing, not in a panic.
            let mut out = std::io::stdout().lock();
            for n in NODES {
                if writeln!(out, "{}  {}", n.name, n.what).is_err() {
                    return ExitCode::FAILURE;
                }
            }
            ExitCode::SUCCESS
        }
        Multicall::Usage(text) => {
            eprintln!("{text}");
            ExitCode::from(2)
        }
    }
}
