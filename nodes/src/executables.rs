//! The node executables: one table of what `ros2 run phantom <node>` can start.
//!
//! Each node is its own executable for cargo and colcon (`src/bin/<node>.rs`, a line calling
//! [`main`]), and all of them are one program, `phantom_nodes` (`src/multicall.rs`), which
//! runs the node its own name says: `deploy/install.sh` installs it once with a link per node
//! in `PREFIX/lib/phantom/`, so the robot stores the stack once, not once per node (every
//! node links the whole stack: DDS, grid, networks, NMPC).
use std::path::Path;
use std::process::ExitCode;

use anyhow::Result;
use phantom_policy::Task;

/// One node executable.
#[derive(Debug, Clone, Copy)]
pub struct NodeExecutable {
    /// Its executable and default node name (`ros2 run phantom <name>`).
    pub name: &'static str,
    /// What it does, for `phantom_nodes --list`.
    pub what: &'static str,
    /// Runs it on the arguments after the executable's name.
    pub run: fn(Vec<String>) -> Result<()>,
}

/// Every node executable. `src/bin/` holds one file per entry (a test checks both lists).
pub const NODES: [NodeExecutable; 7] = [
    NodeExecutable {
        name: "under_canopy",
        what: "under-canopy navigation: the grid policy down a crop row",
        run: under_canopy,
    },
    NodeExecutable {
        name: "row_change",
        what: "the row change to the neighbour row (the same pipeline, row-change models)",
        run: row_change,
    },
    NodeExecutable {
        name: "field",
        what: "whole-field autonomy: row, row change, next row (a serpentine)",
        run: crate::field_node::run,
    },
    NodeExecutable {
        name: "waypoint",
        what: "waypoint following with the exported policy",
        run: crate::waypoint_node::run,
    },
    NodeExecutable {
        name: "nmpc_expert",
        what: "the NMPC waypoint follower that records demonstrations",
        run: crate::nmpc_expert_node::run,
    },
    NodeExecutable {
        name: "record",
        what: "records topics to an MCAP bag",
        run: crate::record_node::run,
    },
    NodeExecutable {
        name: "twin",
        what: "the digital twin: odometry and IMU from /cmd_vel",
        run: crate::twin_node::run,
    },
];

fn under_canopy(argv: Vec<String>) -> Result<()> {
    crate::grid_policy_node::run(Task::UNDER_CANOPY, "under_canopy", argv)
}

fn row_change(argv: Vec<String>) -> Result<()> {
    crate::grid_policy_node::run(Task::ROW_CHANGE, "row_change", argv)
}

/// The node executable called `name`.
pub fn find(name: &str) -> Option<&'static NodeExecutable> {
    NODES.iter().find(|n| n.name == name)
}

/// Runs the node `name` on `argv` (the arguments after the executable's name); its error,
/// with its causes, on stderr and as the exit code.
pub fn main(name: &str, argv: Vec<String>) -> ExitCode {
    let Some(node) = find(name) else {
        eprintln!("phantom: no node `{name}` (nodes: {})", names().join(", "));
        return ExitCode::from(2);
    };
    match (node.run)(argv) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {}", crate::error_text::anyhow_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// What `phantom_nodes` runs for the command line `args` (`args[0]` the path it was started
/// as): the node its file name names (a link `lib/phantom/under_canopy` to it), else the node
/// its first argument names (`phantom_nodes under_canopy --ros-args …`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Multicall {
    /// Run the node on these arguments.
    Run(&'static str, Vec<String>),
    /// `--list`: print the nodes.
    List,
    /// Neither: the usage line to print, exit 2.
    Usage(String),
}

/// Chooses what `phantom_nodes` runs for `args`.
pub fn multicall(args: &[String]) -> Multicall {
    let called = args
        .first()
        .and_then(|a| Path::new(a).file_name())
        .and_then(|f| f.to_str())
        .unwrap_or("");
    if let Some(node) = find(called) {
        return Multicall::Run(node.name, args[1..].to_vec());
    }
    match args.get(1).map(String::as_str) {
        Some("--list") => Multicall::List,
        Some(first) if find(first).is_some() => {
            Multicall::Run(find(first).map_or("", |n| n.name), args[2..].to_vec())
        }
        other => Multicall::Usage(format!(
            "{}usage: phantom_nodes NODE [--ros-args …] (or run it through a link named after \
             the node); nodes: {}",
            other.map_or(String::new(), |o| format!("phantom_nodes: no node `{o}`\n")),
            names().join(", ")
        )),
    }
}

/// The nodes' names, in [`NODES`] order.
pub fn names() -> Vec<&'static str> {
    NODES.iter().map(|n| n.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_link_named_after_a_node_runs_it_with_every_argument() {
        assert_eq!(
            multicall(&args(&[
                "/opt/phantom/lib/phantom/row_change",
                "--ros-args",
                "-p",
                "x:=1"
            ])),
            Multicall::Run("row_change", args(&["--ros-args", "-p", "x:=1"]))
        );
    }

    #[test]
    fn the_program_itself_runs_the_node_its_first_argument_names() {
        assert_eq!(
            multicall(&args(&["target/debug/phantom_nodes", "twin", "--ros-args"])),
            Multicall::Run("twin", args(&["--ros-args"]))
        );
        assert_eq!(
            multicall(&args(&["phantom_nodes", "--list"])),
            Multicall::List
        );
        let Multicall::Usage(u) = multicall(&args(&["phantom_nodes", "under_canopi"])) else {
            panic!("a misspelt node must be a usage error");
        };
        assert!(u.contains("no node `under_canopi`") && u.contains("under_canopy, row_change"));
        assert!(matches!(
            multicall(&args(&["phantom_nodes"])),
            Multicall::Usage(_)
        ));
        assert!(matches!(multicall(&[]), Multicall::Usage(_)));
    }

    /// `src/bin/` (what cargo and colcon build and install) and [`NODES`] (what the installed
    /// program runs) name the same nodes.
    #[test]
    fn every_node_executable_is_in_the_table_and_nothing_else() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/bin");
        let mut bins: Vec<String> = std::fs::read_dir(&dir)
            .expect("src/bin")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|e| e == "rs"))
            .map(|p| {
                p.file_stem()
                    .and_then(|s| s.to_str())
                    .expect("utf8")
                    .to_string()
            })
            .collect();
        bins.sort();
        let mut table: Vec<String> = names().into_iter().map(String::from).collect();
        table.sort();
        assert_eq!(bins, table);
    }
}
