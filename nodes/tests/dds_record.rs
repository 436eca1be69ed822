//! `record` against a real rclpy publisher over Fast DDS: every message arrives in the bag with
//! its values, the bag has rosbag2's conventions (read back by `phantom_bag`), and SIGINT
//! finishes it cleanly.
mod common;

use common::repo;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use phantom_bag::{BagReader, Filter};
use phantom_msgs::{Imu, Odometry, Twist};

#[test]
fn record_writes_what_an_rclpy_peer_publishes() {
    let python = common::python();
    let dir_guard = common::TestDir::new("dds-record");
    let dir = dir_guard.path().to_path_buf();
    let bag = dir.join("run.mcap");
    let domain = (30 + std::process::id() % 190).to_string();
    let mut record = Command::new(env!("CARGO_BIN_EXE_record"))
        .args(["--ros-args", "-p"])
        .arg(format!("output:={}", bag.display()))
        // One file: the package's record.yaml splits every 5 min (then `run_0.mcap`, ...).
        .args(["-p", "split_duration_s:=0.0"])
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::piped())
        .spawn()
        .expect("start record");
    let out = dir.join("sent.json");
    let status = Command::new(&python)
        .arg(repo().join("tests/python/record_peer.py"))
        .arg(&out)
        .env("ROS_DOMAIN_ID", &domain)
        .status()
        .expect("peer");
    assert!(status.success(), "record peer failed");
    // SIGINT, as ros2 launch and Ctrl-C do.
    let pid = record.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .expect("kill")
        .success());
    let t0 = Instant::now();
    let code = loop {
        if let Some(s) = record.try_wait().expect("wait") {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "record did not stop on SIGINT"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let stderr = std::io::read_to_string(record.stderr.take().expect("stderr")).unwrap_or_default();
    assert!(code.success(), "record exit {code}: {stderr}");

    let sent: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("sent")).expect("json");
    let reader = BagReader::open(&bag).expect("bag opens");
    let mut imu = Vec::new();
    let mut odom = Vec::new();
    let mut cmd = Vec::new();
    for m in reader.messages(Filter::default()).expect("messages") {
        let m = m.expect("message");
        match m.topic() {
            "/bno055/imu" => imu.push(m.decode::<Imu>().expect("imu").angular_velocity.z),
            "/dlio/odom_node/odom" => {
                odom.push(m.decode::<Odometry>().expect("odom").pose.pose.position.x)
            }
            "/cmd_vel" => {
                let t = m.decode::<Twist>().expect("twist");
                cmd.push(vec![t.linear.x, t.angular.z]);
            }
            _ => {}
        }
    }
    let as_vec = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .expect("array")
            .iter()
            .filter_map(serde_json::Value::as_f64)
            .collect()
    };
    // Imu and odometry are best effort on loopback: allow none lost here, as the rates are low.
    assert_eq!(imu, as_vec(&sent["imu"]), "imu values in the bag");
    assert_eq!(odom, as_vec(&sent["odom"]), "odometry values in the bag");
    let want_cmd: Vec<Vec<f64>> = sent["cmd"]
        .as_array()
        .expect("cmd")
        .iter()
        .map(as_vec)
        .collect();
    assert_eq!(cmd, want_cmd, "cmd_vel values in the bag");
}
