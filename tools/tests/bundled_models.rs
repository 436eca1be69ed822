//! The bundled models load as the nodes load them: `phantom doctor --mode M` with the node's
//! default params (`params/M.yaml`, no overrides) resolves `model_dir` to `models/M` and the
//! policy loader accepts the model's contract (task, variant, observation and grid geometry).
//! No topic is published on the test's `ROS_DOMAIN_ID`, so the topic rows fail; only the
//! params and models rows are checked.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::status_of;
use std::process::Command;

fn doctor(mode: &str, offset: u32) -> String {
    doctor_with(mode, &[], offset)
}

fn doctor_with(mode: &str, ros_args: &[&str], offset: u32) -> String {
    let domain = 20 + (std::process::id() + offset) % 200;
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["doctor", "--mode", mode, "--listen-s", "0.2"])
        .args(ros_args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("AMENT_PREFIX_PATH")
        .output()
        .expect("run doctor");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_row_change_node_loads_the_bundled_vq_lpc_row_change_model_by_default() {
    let table = doctor("row_change", 37);
    assert_eq!(status_of(&table, "params row_change").0, "OK", "{table}");
    let (st, detail) = status_of(&table, "models");
    assert_eq!(st, "OK", "{table}");
    assert!(detail.contains("models/row_change_vq:"), "{detail}");
}

#[test]
fn the_under_canopy_node_loads_the_bundled_phantom_model_by_default() {
    let table = doctor("under_canopy", 53);
    assert_eq!(status_of(&table, "params under_canopy").0, "OK", "{table}");
    let (st, detail) = status_of(&table, "models");
    assert_eq!(st, "OK", "{table}");
    assert!(detail.contains("models/phantom:"), "{detail}");
}

/// Every folder of `models/`: the node of its task, the variant and conditioning its model
/// card gives to set, and that the node accepts it with them.
const BUNDLED: [(&str, &str, &str, bool); 9] = [
    ("waypoint", "waypoint", "lpc", false),
    ("waypoint", "waypoint_vq", "vq-lpc", false),
    ("waypoint", "waypoint_wide", "lpc", true),
    ("under_canopy", "under_canopy", "lpc", false),
    ("under_canopy", "under_canopy_vq", "vq-lpc", false),
    ("under_canopy", "phantom", "lpc", false),
    ("under_canopy", "vq_phantom", "vq-lpc", false),
    ("row_change", "row_change", "lpc", false),
    ("row_change", "row_change_vq", "vq-lpc", false),
];

#[test]
fn every_bundled_model_loads_in_the_node_of_its_task_with_the_params_its_card_gives() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut folders: Vec<String> = std::fs::read_dir(&models)
        .expect("models/")
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    folders.sort();
    let mut listed: Vec<String> = BUNDLED.iter().map(|b| b.1.to_string()).collect();
    listed.sort();
    assert_eq!(
        folders, listed,
        "a bundled model without its row in BUNDLED"
    );
    for (i, (mode, dir, variant, conditioned)) in BUNDLED.into_iter().enumerate() {
        let model_dir = format!("model_dir:={dir}");
        let variant = format!("variant:={variant}");
        let conditioned = format!("conditioned:={conditioned}");
        let args = [
            "--ros-args",
            "-p",
            &model_dir,
            "-p",
            &variant,
            "-p",
            &conditioned,
        ];
        let table = doctor_with(mode, &args, 71 + i as u32);
        let (st, detail) = status_of(&table, "models");
        assert_eq!(st, "OK", "{dir} in {mode}:\n{table}");
        assert!(detail.contains(&format!("models/{dir}:")), "{detail}");
    }
}

#[test]
fn model_dir_alone_switches_between_the_bundled_models_of_a_task() {
    for (i, (mode, dir, variant, _)) in BUNDLED.into_iter().enumerate() {
        let model_dir = format!("model_dir:={dir}");
        let table = doctor_with(mode, &["--ros-args", "-p", &model_dir], 91 + i as u32);
        assert_eq!(
            status_of(&table, &format!("params {mode}")).0,
            "OK",
            "{table}"
        );
        let (st, detail) = status_of(&table, "models");
        assert_eq!(st, "OK", "{dir} in {mode} with -p model_dir only:\n{table}");
        let want = if variant == "lpc" { "Lpc" } else { "VqLpc" };
        assert!(
            detail.contains(&format!("models/{dir}:")) && detail.contains(want),
            "{detail}"
        );
    }
}

#[test]
fn a_parameter_that_contradicts_the_model_stops_the_node_naming_both_values() {
    // The node itself, as `ros2 run` starts it: it refuses before it opens DDS.
    let domain = 20 + (std::process::id() + 113) % 200;
    for (exe, args, both) in [
        (
            common::exe("under_canopy"),
            vec!["--ros-args", "-p", "grid.resolution_m:=0.05"],
            ["is 0.05", "trained with 0.125"],
        ),
        (
            common::exe("row_change"),
            vec!["--ros-args", "-p", "variant:=lpc"],
            ["is lpc", "trained with vq-lpc"],
        ),
        (
            common::exe("waypoint"),
            vec![
                "--ros-args",
                "-p",
                "model_dir:=waypoint_vq",
                "-p",
                "variant:=lpc",
            ],
            ["is lpc", "trained with vq-lpc"],
        ),
    ] {
        let out = Command::new(&exe)
            .args(&args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env_remove("AMENT_PREFIX_PATH")
            .output()
            .expect("run the node");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{} {args:?} started:\n{stderr}",
            exe.display()
        );
        for text in both {
            assert!(
                stderr.contains(text),
                "{} {args:?}: {stderr}",
                exe.display()
            );
        }
        assert_eq!(
            stderr.matches("trained with").count(),
            1,
            "the cause is said once: {stderr}"
        );
    }
}
