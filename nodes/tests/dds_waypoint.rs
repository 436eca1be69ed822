//! `waypoint` in closed loop over Fast DDS: an rclpy unicycle integrates the node's /cmd_vel
//! and publishes odometry; the node follows a nav_msgs/Path, then a /goal_pose, reports its
//! progress on /phantom/status, and stops with a zero command on SIGINT.
//!
//! The models are a known linear controller written as an LPC pair (encoder: latent = the
//! waypoint in the robot frame; decoder: v = 0.6·x, ω = 2.5·y), so success is decided by the
//! node's plumbing — frames, route progress, safety limits — not by training.
mod common;

use common::repo;
use std::process::Command;

#[test]
fn waypoint_follows_a_path_then_a_goal_in_closed_loop() {
    let python = common::python();
    let dir_guard = common::TestDir::new("dds-wp");
    let dir = dir_guard.path().to_path_buf();
    common::write_waypoint_models(&dir);
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        format!(
            "waypoint:\n  ros__parameters:\n    model_dir: {}\n    tolerance_m: 0.25\n",
            dir.display()
        ),
    )
    .expect("params");
    let out = dir.join("wp.json");
    let status = Command::new(&python)
        .arg(repo().join("tests/python/waypoint_peer.py"))
        .arg(&out)
        .arg(env!("CARGO_BIN_EXE_waypoint"))
        .arg(&params)
        .env("ROS_DOMAIN_ID", (40 + std::process::id() % 180).to_string())
        .status()
        .expect("peer");
    assert!(status.success(), "waypoint peer failed");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("out")).expect("json");
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(
        r["done"]["route"].is_number(),
        "the path was never completed; node stderr:\n{stderr}"
    );
    assert!(
        r["done"]["goal"].is_number(),
        "the goal was never reached; node stderr:\n{stderr}"
    );
    // Progress is reported in order, 0 → 1 → 2 → done.
    let mut seen = Vec::new();
    for s in r["statuses"].as_array().expect("statuses") {
        if let Some(i) = s["route"]["index"].as_u64() {
            if seen.last() != Some(&i) {
                seen.push(i);
            }
        }
        if s["route"]["state"] == "goal-sent" {
            break;
        }
    }
    assert_eq!(seen, [0, 1, 2], "route indices in order");
    // The robot passed within the tolerance (plus one odometry step) of every waypoint.
    let traj = r["traj"].as_array().expect("traj");
    let points: Vec<(f64, f64)> = r["route"]
        .as_array()
        .expect("route")
        .iter()
        .map(|w| (w[0].as_f64().unwrap_or(0.0), w[1].as_f64().unwrap_or(0.0)))
        .collect();
    for (wx, wy) in points {
        let closest = traj
            .iter()
            .map(|t| (t[1].as_f64().unwrap_or(0.0) - wx).hypot(t[2].as_f64().unwrap_or(0.0) - wy))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest <= 0.25 + 0.05,
            "closest approach to ({wx}, {wy}) was {closest:.3} m"
        );
    }
    // Safety limits held on the wire.
    assert!(traj
        .iter()
        .all(|t| t[4].as_f64().unwrap_or(0.0).abs() <= 1.2 + 1e-9
            && t[5].as_f64().unwrap_or(0.0).abs() <= 6.0 + 1e-9));
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
    assert_eq!(
        r["final_cmd"],
        serde_json::json!([0.0, 0.0]),
        "the last command is not zero"
    );
}
