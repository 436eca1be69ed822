//! A demonstration recorded by `nmpc_expert` while it drives the `twin` node over DDS has
//! exactly the format `phantom sim` writes (same topics, same types), both decode with the
//! Python `mcap` + `mcap-ros2-support` and `rosbags` readers with equal values, the robot
//! really followed the route (its odometry ends at the last waypoint), and `phantom replay
//! --node nmpc_expert` of the demonstration gives its every command bit for bit (the bag logs
//! odometry at the node's receive times and commands at its tick times).
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::{python, repo};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use phantom_bag::{BagReader, Filter};
use phantom_msgs::Odometry;
use serde_json::{json, Value};

fn stop(mut child: Child, what: &str) {
    let pid = child.id().to_string();
    let _ = Command::new("kill").args(["-INT", &pid]).status();
    let t0 = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            assert!(s.success(), "{what} exited with {s}");
            return;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("{what} did not stop on SIGINT");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Topic → type of a bag, and its messages as the JSON lines bag_read_check.py expects.
fn inspect(bag: &Path) -> (BTreeMap<String, String>, Vec<Value>) {
    let reader = BagReader::open(bag).expect("bag opens");
    let mut types = BTreeMap::new();
    let mut lines = Vec::new();
    for m in reader.messages(Filter::default()).expect("messages") {
        let m = m.expect("message");
        types.insert(m.topic().to_owned(), m.type_name().to_owned());
        lines.push(json!({
            "topic": m.topic(), "log_time": m.log_time, "publish_time": m.publish_time,
            "type": m.type_name(), "msg": m.to_json().expect("json").expect("supported"),
        }));
    }
    (types, lines)
}

fn python_readers_agree(bag: &Path, expected: &[Value], dir: &Path) {
    let exp = dir.join(format!(
        "{}.expected.jsonl",
        bag.file_stem().and_then(|s| s.to_str()).unwrap_or("bag")
    ));
    std::fs::write(
        &exp,
        expected
            .iter()
            .map(Value::to_string)
            .collect::<Vec<_>>()
            .join("\n"),
    )
    .expect("expected");
    let report = dir.join("report.json");
    let status = Command::new(python())
        .arg(repo().join("tests/python/bag_read_check.py"))
        .args([bag, &exp, &report])
        .status()
        .expect("bag_read_check.py");
    assert!(
        status.success(),
        "bag_read_check.py failed on {}",
        bag.display()
    );
    let r: Value = serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("json");
    assert_eq!(
        r["failures"],
        json!([]),
        "{}: Python readers disagree",
        bag.display()
    );
    assert_eq!(r["counts"]["mcap_ros2"], json!(expected.len()));
    assert_eq!(r["counts"]["rosbags"], json!(expected.len()));
}

#[test]
fn nmpc_expert_over_dds_records_the_same_format_as_phantom_sim() {
    let dir_guard = common::TestDir::new("dds-nmpc");
    let dir = dir_guard.path().to_path_buf();

    let sim_bag = dir.join("sim.mcap");
    let status = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .current_dir(repo())
        .args([
            "sim",
            "--expert",
            "nmpc",
            "--config",
            "fast",
            "--episodes",
            "1",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&sim_bag)
        .status()
        .expect("phantom sim");
    assert!(status.success(), "phantom sim failed");

    let domain = (60 + std::process::id() % 160).to_string();
    let live_bag = dir.join("live.mcap");
    let params = dir.join("nmpc.yaml");
    std::fs::write(
        &params,
        format!(
            "nmpc_expert:\n  ros__parameters:\n    config: fast\n    configs:\n      fast:\n        v_ref_m_s: 0.9\n        horizon: 20\n    waypoints: [[1.5, 0.0], [2.5, 0.8], [3.0, 1.5]]\n    output: {}\n",
            live_bag.display()
        ),
    )
    .expect("params");
    let twin = Command::new(common::exe("twin"))
        .args(["--ros-args", "--params-file"])
        .arg(repo().join("params/twin.yaml"))
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::null())
        .spawn()
        .expect("twin");
    let nmpc = Command::new(common::exe("nmpc_expert"))
        .args(["--ros-args", "--params-file"])
        .arg(&params)
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::null())
        .spawn()
        .expect("nmpc_expert");
    std::thread::sleep(Duration::from_secs(14));
    stop(nmpc, "nmpc_expert");
    stop(twin, "twin");

    let (sim_types, sim_lines) = inspect(&sim_bag);
    let (live_types, live_lines) = inspect(&live_bag);
    assert_eq!(
        live_types, sim_types,
        "topics and types of the live and simulated demonstrations"
    );
    let last = BagReader::open(&live_bag)
        .expect("live bag")
        .messages(Filter::topics(["/dlio/odom_node/odom"]))
        .expect("odom")
        .filter_map(Result::ok)
        .last()
        .expect("odometry recorded")
        .decode::<Odometry>()
        .expect("odometry");
    let p = last.pose.pose.position;
    assert!(
        (p.x - 3.0).hypot(p.y - 1.5) < 0.3,
        "the robot ended at ({:.2}, {:.2}), not at the last waypoint",
        p.x,
        p.y
    );
    python_readers_agree(&sim_bag, &sim_lines, &dir);
    python_readers_agree(&live_bag, &live_lines, &dir);

    let report = dir.join("replay-report");
    let replay = dir.join("replay.mcap");
    common::replay_ok(
        &live_bag,
        "nmpc_expert",
        &params,
        &replay,
        &[Path::new("--report"), &report],
    );
    let r: Value =
        serde_json::from_slice(&std::fs::read(report.join("report.json")).expect("report"))
            .expect("report json");
    let a = &r["agreement"];
    let pairs = a["pairs"].as_u64().expect("pairs");
    assert!(pairs >= 50, "{a}");
    assert_eq!(
        a["identical"].as_u64(),
        Some(pairs),
        "replay differs from the demo: {a}"
    );
    eprintln!("nmpc_expert's demonstration: {pairs} of {pairs} commands replayed bit for bit");
}
