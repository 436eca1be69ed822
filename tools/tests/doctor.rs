//! `phantom doctor` against a robot with faults: an rclpy peer (Fast DDS, own `ROS_DOMAIN_ID`)
//! publishes a healthy cloud, odometry too slow and with stamps 3 s old, no IMU, and listens
//! to /cmd_vel as TwistStamped. The doctor, run from an ament prefix laid out by
//! `deploy/install.sh`, must name each fault in its table and exit non-zero; params and models
//! written with the node's contract load OK, and a params override that breaks the contract
//! is reported naming the model field.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::{install, python, repo, status_of};
use std::process::Command;

use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::Variant;
use serde_json::Value;

#[test]
fn doctor_names_each_fault_of_a_live_robot() {
    let dir_guard = common::TestDir::new("doctor");
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 3);
    let models = common::write_models(&dir, &fixture);
    let params = common::write_model_params(&dir, "under_canopy", &models);
    let doctor = prefix.join("lib/phantom/phantom");
    let domain = 20 + (std::process::id() + 101) % 200;
    let out = dir.join("peer.json");
    let status = Command::new(python())
        .arg(repo().join("tests/python/doctor_peer.py"))
        .arg(&out)
        .arg("--")
        .arg(&doctor)
        .args(["doctor", "--listen-s", "4", "--ros-args", "--params-file"])
        .arg(&params)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .status()
        .expect("run the rclpy peer");
    assert!(status.success(), "the rclpy peer failed");
    let r: Value =
        serde_json::from_slice(&std::fs::read(&out).expect("peer output")).expect("json");
    let table = r["stdout"].as_str().unwrap_or_default();
    let stderr = r["stderr"].as_str().unwrap_or_default();
    eprintln!("{table}\n{stderr}");
    assert_eq!(r["code"], 1, "a FAIL must give a non-zero exit code");
    assert!(stderr.contains("check(s) failed"), "{stderr}");

    assert_eq!(status_of(table, "params under_canopy").0, "OK");
    let (st, detail) = status_of(table, "models");
    assert_eq!(st, "OK", "{detail}");
    assert!(detail.contains("10 Hz"), "{detail}");
    assert_eq!(
        status_of(table, "params record").0,
        "OK",
        "installed record.yaml must load"
    );
    assert_eq!(status_of(table, "clock").0, "OK");
    // Healthy cloud: rate near 10 Hz, fresh stamps.
    let (st, detail) = status_of(table, "topic /livox/lidar");
    assert_eq!(st, "OK", "{detail}");
    assert_eq!(status_of(table, "stamps /livox/lidar").0, "OK");
    // No IMU: the node needs it to drive.
    let (st, detail) = status_of(table, "topic /bno055/imu");
    assert_eq!(st, "FAIL", "{detail}");
    assert!(detail.contains("no sensor_msgs/msg/Imu"), "{detail}");
    // Odometry at 5 Hz (optional for under_canopy): slow is a warning; 3 s stamps fail.
    let (st, detail) = status_of(table, "topic /dlio/odom_node/odom");
    assert_eq!(st, "WARN", "{detail}");
    assert!(detail.contains("too slow"), "{detail}");
    let (st, detail) = status_of(table, "stamps /dlio/odom_node/odom");
    assert_eq!(st, "FAIL", "{detail}");
    assert!(detail.contains("s old"), "{detail}");
    let age: f64 = detail
        .split_whitespace()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .expect("age in the detail");
    assert!(
        (2.9..3.5).contains(&age),
        "odom stamps are 3 s old, doctor says {age}"
    );
    // The base listens for TwistStamped; the node would publish Twist.
    let (st, detail) = status_of(table, "topic /cmd_vel");
    assert_eq!(st, "FAIL", "{detail}");
    assert!(
        detail.contains("geometry_msgs/msg/TwistStamped"),
        "{detail}"
    );
}

#[test]
fn doctor_reports_a_model_contract_mismatch_by_field() {
    let dir_guard = common::TestDir::new("doctor-models");
    let dir = dir_guard.path().to_path_buf();
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("models dir");
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 4);
    std::fs::write(models.join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    let domain = 20 + (std::process::id() + 151) % 200;
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["doctor", "--listen-s", "0.5", "--ros-args", "-p"])
        .arg(format!("model_dir:={}", models.display()))
        .args(["-p", "grid.cells_x:=32"])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .output()
        .expect("run doctor");
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{table}");
    // The models state their grid (64 × 64 cells); a parameter that sets another is refused
    // with both values, as the node itself refuses it at start-up.
    let (st, detail) = status_of(&table, "params under_canopy");
    assert_eq!(st, "FAIL", "{table}");
    assert!(
        detail.contains("`grid.cells_x` is 32")
            && detail.contains("trained with 64")
            && detail.contains("phantom.grid.cells_x"),
        "{detail}"
    );
    // Nobody publishes on this domain: every required input is a FAIL, not a hang or a panic.
    assert_eq!(status_of(&table, "topic /livox/lidar").0, "FAIL", "{table}");
}
