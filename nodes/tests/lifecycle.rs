//! Every node is a managed node: started bare from an installed prefix (as `ros2 run phantom
//! <node>` starts it), it is active at once (autostart), and rclpy drives its lifecycle
//! through the `lifecycle_msgs` services (`tests/python/lifecycle_peer.py`): deactivated it
//! publishes nothing, a transition that does not leave its state is refused, it comes back
//! when activated, and goes through cleanup, configure and shutdown to finalized, with every
//! step on `~/transition_event`. Each test has its own `ROS_DOMAIN_ID`.
mod common;

use std::process::Command;

use common::{install, python, repo, TestDir};
use serde_json::{json, Value};

fn domain(offset: u32) -> u32 {
    // bare_nodes uses 100..200; these stay clear of it.
    200 + (std::process::id() + offset) % 30
}

/// Runs the peer around `node` with ROS arguments `extra`.
fn drive(node: &str, offset: u32, extra: &[&str]) -> Value {
    let guard = TestDir::new(&format!("lifecycle-{node}-{offset}"));
    let dir = guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let out = dir.join("peer.json");
    let status = Command::new(python())
        .arg(repo().join("tests/python/lifecycle_peer.py"))
        .arg(&out)
        .arg(node)
        .args(extra)
        .env("ROS_DOMAIN_ID", domain(offset).to_string())
        .env("AMENT_PREFIX_PATH", &prefix)
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .status()
        .expect("peer");
    assert!(status.success(), "the lifecycle peer failed");
    serde_json::from_slice(&std::fs::read(&out).expect("out")).expect("json")
}

/// The lifecycle of `node`, judged: `publishes` says whether it publishes something the peer
/// counts (commands, or the twin's odometry) while active.
fn managed(node: &str, offset: u32, publishes: bool) {
    let r = drive(node, offset, &[]);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(r["error"].is_null(), "{}: {}\n{stderr}", node, r["error"]);
    assert_eq!(
        r["initial"],
        json!([3, "active"]),
        "autostart; stderr:\n{stderr}"
    );
    assert_eq!(
        r["states"].as_array().map(Vec::len),
        Some(11),
        "{}",
        r["states"]
    );
    assert_eq!(r["available"], json!(["deactivate", "shutdown"]));
    let steps: Vec<(Value, bool, Value)> = r["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(|s| {
            (
                s["request"].clone(),
                s["success"] == true,
                s["state"][1].clone(),
            )
        })
        .collect();
    let expected = [
        (json!(4), true, "inactive"),
        (json!("deactivate"), false, "inactive"),
        (json!("activate"), true, "active"),
        (json!("deactivate"), true, "inactive"),
        (json!("cleanup"), true, "unconfigured"),
        (json!("configure"), true, "inactive"),
        (json!("shutdown"), true, "finalized"),
    ];
    let expected: Vec<(Value, bool, Value)> = expected
        .into_iter()
        .map(|(r, ok, s)| (r, ok, json!(s)))
        .collect();
    assert_eq!(steps, expected, "stderr:\n{stderr}");
    let count = |k: &str| r[k].as_u64().unwrap_or(u64::MAX);
    if publishes {
        assert!(
            count("active_outputs") > 5,
            "{node} active: {}",
            r["active_outputs"]
        );
        assert!(
            count("reactivated_outputs") > 5,
            "{node} reactivated: {}",
            r["reactivated_outputs"]
        );
    }
    assert_eq!(
        count("inactive_outputs"),
        0,
        "{node} published while inactive"
    );
    assert_eq!(
        count("finalized_outputs"),
        0,
        "{node} published when finalized"
    );
    // Each request's step into its transition state and the callback's step out of it.
    let events: Vec<Value> = r["events"].as_array().expect("events").clone();
    let has = |id: u64, from: u64, to: u64| {
        events
            .iter()
            .any(|e| e[0] == id && e[2] == from && e[3] == to)
    };
    for (id, from, to) in [
        (4, 3, 14),
        (40, 14, 2),
        (3, 2, 13),
        (30, 13, 3),
        (2, 2, 11),
        (20, 11, 1),
        (6, 2, 12),
        (50, 12, 4),
    ] {
        assert!(has(id, from, to), "no event {id} {from}→{to} in {events:?}");
    }
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
}

#[test]
fn under_canopy_is_a_managed_node() {
    managed("under_canopy", 0, true);
}

#[test]
fn row_change_is_a_managed_node() {
    managed("row_change", 1, true);
}

#[test]
fn field_is_a_managed_node() {
    managed("field", 2, true);
}

#[test]
fn waypoint_is_a_managed_node() {
    managed("waypoint", 3, true);
}

#[test]
fn nmpc_expert_is_a_managed_node() {
    managed("nmpc_expert", 4, true);
}

#[test]
fn twin_is_a_managed_node() {
    managed("twin", 5, true);
}

#[test]
fn record_is_a_managed_node() {
    managed("record", 6, false);
}

#[test]
fn without_autostart_a_node_waits_unconfigured_until_a_manager_configures_it() {
    let r = drive("under_canopy", 7, &["-p", "autostart:=false"]);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(r["error"].is_null(), "{}\n{stderr}", r["error"]);
    assert_eq!(
        r["initial"],
        json!([1, "unconfigured"]),
        "stderr:\n{stderr}"
    );
    assert_eq!(r["unconfigured_outputs"], 0, "commands while unconfigured");
    let first: Vec<&Value> = r["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .take(2)
        .collect();
    assert_eq!(first[0]["state"], json!([2, "inactive"]), "{first:?}");
    assert_eq!(first[1]["state"], json!([3, "active"]), "{first:?}");
    assert!(
        r["active_outputs"].as_u64().unwrap_or(0) > 5,
        "no commands once activated; stderr:\n{stderr}"
    );
}
