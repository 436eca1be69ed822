//! The robot's deployment files: the installed prefix has the launch file and a setup script;
//! the launch file, evaluated for every mode (tests/python/launch_check.py, with the package
//! found through ament_index_python as `ros2 launch` finds it), starts executables that exist
//! with params files that exist and load into the nodes' own params structs, and remaps the
//! sensors on both nodes; the systemd unit and the sysctl file say what the robot needs.
mod common;

use common::{install, python, repo};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use phantom::field_node::FieldNodeParams;
use phantom::grid_policy_node::GridPolicyNodeParams;
use phantom::record_node::RecordParams;
use phantom::waypoint_node::WaypointNodeParams;
use phantom::{params, ros_args::RosArgs};
use phantom_policy::{NodeKind, Task};
use serde_json::Value;

fn load_params(exec: &str, name: &str, file: &str) {
    let args = RosArgs {
        params_files: vec![PathBuf::from(file)],
        ..RosArgs::default()
    };
    let r = match (exec, exec.parse::<Task>().map(|t| t.spec().node)) {
        (_, Ok(NodeKind::WaypointPolicy)) => {
            params::load::<WaypointNodeParams>(name, &args).map(|_| ())
        }
        (_, Ok(NodeKind::GridPolicy)) => {
            params::load::<GridPolicyNodeParams>(name, &args).map(|_| ())
        }
        ("record", _) => params::load::<RecordParams>(name, &args).map(|_| ()),
        ("field", _) => params::load::<FieldNodeParams>(name, &args).map(|_| ()),
        (other, _) => panic!("the launch file starts {other}, which this test does not know"),
    };
    r.unwrap_or_else(|e| panic!("{file} does not load for {exec}: {e}"));
}

/// The launch file's navigation modes: every task's node, and the field node.
fn modes() -> Vec<&'static str> {
    Task::ALL
        .iter()
        .map(|t| t.as_str())
        .chain(["field"])
        .collect()
}

#[test]
fn launch_file_starts_installed_nodes_with_installed_params() {
    let dir_guard = common::TestDir::new("deploy");
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    // Every node of `nodes/src/bin/` is a link to the one installed program, which lists
    // the same nodes.
    let lib = prefix.join("lib/phantom");
    let listed = Command::new(lib.join("phantom_nodes"))
        .arg("--list")
        .output()
        .expect("run phantom_nodes --list");
    assert!(listed.status.success());
    let listed: Vec<String> = String::from_utf8_lossy(&listed.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect();
    let mut bins: Vec<String> = std::fs::read_dir(repo().join("nodes/src/bin"))
        .expect("nodes/src/bin")
        .filter_map(|e| {
            let p = e.expect("entry").path();
            p.file_stem().and_then(|s| s.to_str()).map(String::from)
        })
        .collect();
    bins.sort();
    let mut sorted = listed.clone();
    sorted.sort();
    assert_eq!(sorted, bins, "phantom_nodes --list against nodes/src/bin/");
    for node in &listed {
        let link = std::fs::read_link(lib.join(node)).expect("a node is a link");
        assert_eq!(link, Path::new("phantom_nodes"), "{node}");
    }
    let launch = prefix.join("share/phantom/launch/phantom.launch.xml");
    assert!(launch.is_file(), "launch file not installed");
    for f in [
        "systemd/phantom.service",
        "sysctl/60-phantom-dds.conf",
        "README.md",
        "package.xml",
    ] {
        assert!(
            prefix.join("share/phantom").join(f).is_file(),
            "share/phantom/{f} not installed"
        );
    }

    let out = Command::new(python())
        .arg(repo().join("tests/python/launch_check.py"))
        .arg(&launch)
        .args(modes())
        .env("AMENT_PREFIX_PATH", &prefix)
        .output()
        .expect("run launch_check.py");
    assert!(
        out.status.success(),
        "launch file does not evaluate: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout).expect("json");
    let sensors = [
        "/livox/lidar",
        "/bno055/imu",
        "/dlio/odom_node/odom",
        "/cmd_vel",
    ];
    for mode in modes() {
        let nodes = r[mode].as_array().expect("nodes");
        let execs: Vec<&str> = nodes
            .iter()
            .map(|n| n["exec"].as_str().expect("exec"))
            .collect();
        assert_eq!(execs, [mode, "record"], "mode {mode}");
        for n in nodes {
            let exec = n["exec"].as_str().expect("exec");
            assert_eq!(n["pkg"], "phantom");
            assert!(
                prefix.join("lib/phantom").join(exec).is_file(),
                "{exec} not installed"
            );
            let files = n["params_files"].as_array().expect("params");
            assert_eq!(files.len(), 1, "{n}");
            let file = files[0].as_str().expect("path");
            assert!(
                file.starts_with(prefix.join("share/phantom/params").to_str().expect("utf8")),
                "{file} is not the installed share/phantom/params"
            );
            load_params(exec, n["name"].as_str().expect("name"), file);
            let remaps: BTreeMap<String, String> =
                serde_json::from_value(n["remaps"].clone()).expect("remaps");
            for s in sensors {
                assert_eq!(
                    remaps.get(s).map(String::as_str),
                    Some(s),
                    "{exec}: remap of {s}"
                );
            }
        }
        assert_eq!(
            nodes[0]["respawn"], "true",
            "the navigation node is respawned"
        );
    }
    let nodes = r["no_record"].as_array().expect("nodes");
    assert_eq!(nodes.len(), 1, "record:=false must drop the recorder");
    assert_eq!(nodes[0]["remaps"]["/livox/lidar"], "/livox/points");

    // The prefix can be sourced like colcon's: AMENT_PREFIX_PATH and PATH (where the
    // `phantom` command line is when the prefix has it: this package's tests build the nodes
    // only, so the test asks for the folder, not the tools' binary).
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "source {}/local_setup.bash && echo \"$AMENT_PREFIX_PATH\" && echo \"${{PATH%%:*}}\"",
            prefix.display()
        ))
        .env("AMENT_PREFIX_PATH", "/opt/ros/jazzy")
        .output()
        .expect("bash");
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(format!("{}:/opt/ros/jazzy", prefix.display()).as_str())
    );
    assert_eq!(
        lines.next(),
        Some(format!("{}/bin", prefix.display()).as_str())
    );
}

/// `key=value` lines of a systemd unit (last wins, as for systemd's single-valued keys).
fn unit_keys(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('['))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
        .collect()
}

#[test]
fn systemd_unit_and_sysctl_say_what_the_robot_needs() {
    let unit =
        std::fs::read_to_string(repo().join("deploy/systemd/phantom.service")).expect("unit");
    let k = unit_keys(&unit);
    let exec = &k["ExecStart"];
    assert!(exec.contains("source /opt/ros/jazzy/setup.bash"), "{exec}");
    assert!(exec.contains("$PHANTOM_PREFIX/local_setup.bash"), "{exec}");
    assert!(
        exec.contains("exec ros2 launch phantom phantom.launch.xml"),
        "{exec}"
    );
    assert_eq!(
        k["KillSignal"], "SIGINT",
        "nodes publish their zero command on SIGINT"
    );
    assert!(["always", "on-failure"].contains(&k["Restart"].as_str()));
    assert_eq!(k["WantedBy"], "multi-user.target", "started at boot");
    assert!(unit.contains("[Install]") && unit.contains("[Service]") && unit.contains("[Unit]"));
    // systemd's own parser, where there is one (it checks keys and values, not the machine).
    if Path::new("/usr/bin/systemd-analyze").exists() {
        let out = Command::new("systemd-analyze")
            .args(["verify", "--man=no"])
            .arg(repo().join("deploy/systemd/phantom.service"))
            .output()
            .expect("systemd-analyze");
        let err = String::from_utf8_lossy(&out.stderr);
        for line in err.lines() {
            assert!(
                !line.contains("Unknown key") && !line.contains("Failed to parse"),
                "systemd-analyze: {line}"
            );
        }
    } else {
        eprintln!("systemd-analyze not installed: unit checked by keys only");
    }

    let sysctl =
        std::fs::read_to_string(repo().join("deploy/sysctl/60-phantom-dds.conf")).expect("sysctl");
    let values: BTreeMap<&str, u64> = sysctl
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.trim(), v.trim().parse().expect("number")))
        .collect();
    // A 520 KB cloud arrives as one burst of fragments: 4 MiB holds several; RustDDS asks 8 MiB.
    for key in ["net.core.rmem_default", "net.core.wmem_default"] {
        assert!(values[key] >= 4 << 20, "{key} = {}", values[key]);
    }
    for key in ["net.core.rmem_max", "net.core.wmem_max"] {
        assert!(values[key] >= 8 << 20, "{key} = {}", values[key]);
    }
    // Each key is one the kernel has (where /proc/sys is there to ask).
    for key in values.keys() {
        let path = Path::new("/proc/sys").join(key.replace('.', "/"));
        if Path::new("/proc/sys/net/core").exists() && key.starts_with("net.core") {
            assert!(path.exists(), "{key}: no {}", path.display());
        }
    }
}

/// The robot's package is the robot's: none of training (nor candle, which it pulls in on
/// x86-64), of the workstation's tools (their plots, report, simulator) or of plotting is in
/// its dependency graph, so no node executable links them.
#[test]
fn the_robots_package_depends_on_no_training_tools_or_plotting() {
    let out = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
        .current_dir(repo())
        .args([
            "tree",
            "-p",
            "phantom",
            "-e",
            "normal",
            "--prefix",
            "none",
            "--locked",
            "--offline",
        ])
        .output()
        .expect("run cargo tree");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "cargo tree: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needed in ["phantom_policy ", "phantom_pipelines "] {
        assert!(text.lines().any(|l| l.starts_with(needed)), "{text}");
    }
    let foreign: Vec<&str> = text
        .lines()
        .filter(|l| {
            [
                "phantom_train ",
                "candle",
                "phantom_tools ",
                "plotters",
                "image ",
            ]
            .iter()
            .any(|p| l.starts_with(p))
        })
        .collect();
    assert!(
        foreign.is_empty(),
        "the robot's package pulls in {foreign:?}"
    );
}
