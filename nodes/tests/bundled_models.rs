//! The bundled models load as the nodes load them: `phantom doctor --mode M` with the node's
//! default params (`params/M.yaml`, no overrides) resolves `model_dir` to `models/M` and the
//! policy loader accepts the model's contract (task, variant, observation and grid geometry).
//! No topic is published on the test's `ROS_DOMAIN_ID`, so the topic rows fail; only the
//! params and models rows are checked.
mod common;

use common::status_of;
use std::process::Command;

fn doctor(mode: &str, offset: u32) -> String {
    let domain = 20 + (std::process::id() + offset) % 200;
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["doctor", "--mode", mode, "--listen-s", "0.2"])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("AMENT_PREFIX_PATH")
        .output()
        .expect("run doctor");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_row_change_node_loads_the_bundled_row_change_model_by_default() {
    let table = doctor("row_change", 37);
    assert_eq!(status_of(&table, "params row_change").0, "OK", "{table}");
    let (st, detail) = status_of(&table, "models");
    assert_eq!(st, "OK", "{table}");
    assert!(detail.contains("models/row_change:"), "{detail}");
}

#[test]
fn the_under_canopy_node_loads_the_bundled_under_canopy_model_by_default() {
    let table = doctor("under_canopy", 53);
    assert_eq!(status_of(&table, "params under_canopy").0, "OK", "{table}");
    let (st, detail) = status_of(&table, "models");
    assert_eq!(st, "OK", "{table}");
    assert!(detail.contains("models/under_canopy:"), "{detail}");
}
