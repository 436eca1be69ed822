//! Replay equals live for the route-following nodes: `waypoint` and `nmpc_expert` drive the
//! rclpy unicycle of `tests/python/waypoint_peer.py` over Fast DDS (each test on its own
//! `ROS_DOMAIN_ID`), a `record` node records the run (odometry, the routes, `/cmd_vel`,
//! `/phantom/status`), and `phantom replay --node <node>` of that recording must give every
//! recorded command bit for bit: the replay ticks at the node's own tick times, feeds each tick
//! the odometry and routes the node had taken (its status says which), and ages them by the
//! node's receive times. The planner-like peer republishes its unchanged route every second,
//! so the replay must also leave the route (and the NMPC's solver) alone when it comes again.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use phantom_bag::{BagReader, Filter};
use phantom_msgs::{StringMsg, Twist};

const RECORDED: &str = "record:\n  ros__parameters:\n    output: {out}\n    split_duration_s: 0.0\n    topics:\n      /dlio/odom_node/odom: nav_msgs/msg/Odometry\n      /phantom/waypoints: nav_msgs/msg/Path\n      /goal_pose: geometry_msgs/msg/PoseStamped\n      /cmd_vel: geometry_msgs/msg/Twist\n      /phantom/status: std_msgs/msg/String\n";

/// A domain of this test's own.
fn domain(offset: u32) -> u32 {
    30 + (std::process::id() + offset) % 190
}

/// Records `node` (started by the peer with `params`) driving the peer for `seconds`; returns
/// the recording.
fn record_live(dir: &Path, node: &str, params: &Path, seconds: &str, offset: u32) -> PathBuf {
    let recording = dir.join("live.mcap");
    let record_params = dir.join("record.yaml");
    let text = RECORDED.replace("{out}", &recording.display().to_string());
    std::fs::write(&record_params, text).expect("record params");
    // Record from the node's first tick on: the node starts once the recorder is active.
    let mut recorder =
        common::start_record(&record_params, domain(offset), &dir.join("record.log"));
    let out = dir.join("peer.json");
    let status = Command::new(common::python())
        .arg(common::repo().join("tests/python/waypoint_peer.py"))
        .arg(&out)
        .arg(common::exe(node))
        .arg(params)
        .env("ROS_DOMAIN_ID", domain(offset).to_string())
        .env("PHANTOM_PEER_SECONDS", seconds)
        .env("PHANTOM_PEER_REPUBLISH_S", "1.0")
        .stdout(Stdio::null())
        .status()
        .expect("peer");
    assert!(status.success(), "the peer failed");
    let _ = Command::new("kill")
        .args(["-INT", &recorder.id().to_string()])
        .status();
    assert!(recorder.wait().expect("record exits").success(), "record");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("peer out")).expect("peer json");
    assert_eq!(r["exit_code"], 0, "{node}: {}", r["stderr"]);
    recording
}

/// `(log time, v, ω)` of the Twists on `topic`.
fn twists(bag: &Path, topic: &str) -> Vec<(u64, [f64; 2])> {
    let reader = BagReader::open(bag).expect("bag");
    let msgs = reader.messages(Filter::topics([topic])).expect("messages");
    msgs.map(|m| {
        let m = m.expect("message");
        let t: Twist = m.decode().expect("twist");
        (m.log_time, [t.linear.x, t.angular.z])
    })
    .collect()
}

/// Log times of the recorded statuses.
fn status_times(bag: &Path) -> Vec<u64> {
    let reader = BagReader::open(bag).expect("bag");
    let msgs = reader.messages(Filter::topics(["/phantom/status"]));
    msgs.expect("messages")
        .map(|m| {
            let m = m.expect("message");
            let _: StringMsg = m.decode().expect("status");
            m.log_time
        })
        .collect()
}

/// Replays `recording` through `node` with `params`; returns the replayed commands.
fn replay(dir: &Path, recording: &Path, node: &str, params: &Path) -> Vec<(u64, [f64; 2])> {
    let out = dir.join("replay.mcap");
    common::replay_ok(recording, node, params, &out, &[]);
    twists(&out, "/phantom/replay/cmd_vel")
}

/// Every recorded /cmd_vel of a tick equals, bit for bit, the replayed command of that tick
/// (the latest replayed tick at or before it was received: ticks are 0.1 s or more apart, a
/// command arrives within milliseconds). Returns how many compared.
fn assert_bit_for_bit(recording: &Path, replayed: &[(u64, [f64; 2])], node: &str) -> usize {
    let mut recorded = twists(recording, "/cmd_vel");
    let statuses = status_times(recording);
    assert!(!replayed.is_empty(), "{node}: nothing replayed");
    // The node's stop sequence on SIGINT: three zero commands, of no tick.
    let stop = recorded.split_off(recorded.len().saturating_sub(3));
    assert!(
        stop.iter().all(|(_, c)| *c == [0.0, 0.0]),
        "{node}: the last commands {stop:?} are not the stop sequence"
    );
    let first = replayed[0].0;
    let mut compared = 0;
    let mut paired = std::collections::BTreeSet::new();
    let mut differ = Vec::new();
    // Before the first recorded tick the recorder had not matched the node yet.
    for (t, live) in recorded.iter().filter(|(t, _)| *t >= first) {
        let k = replayed.partition_point(|(r, _)| r <= t) - 1;
        let (tick, cmd) = replayed[k];
        assert!(paired.insert(tick), "two recorded commands for tick {tick}");
        let bits = |c: [f64; 2]| c.map(f64::to_bits);
        if bits(*live) != bits(cmd) {
            differ.push((tick, *live, cmd));
        }
        compared += 1;
    }
    assert!(
        differ.is_empty(),
        "{node}: {} of {compared} replayed commands differ from the recorded ones (tick, live, \
         replay): {:?}",
        differ.len(),
        &differ[..differ.len().min(10)]
    );
    // Every replayed tick (one per recorded status) had its command recorded, but for the
    // odd one the best-effort recorder missed.
    assert!(
        compared + 3 >= statuses.len() && compared + 3 >= replayed.len(),
        "{node}: {compared} commands compared, {} statuses recorded, {} ticks replayed",
        statuses.len(),
        replayed.len()
    );
    assert!(
        recorded.iter().any(|(_, c)| c[0].abs() > 0.05),
        "{node} never drove"
    );
    compared
}

#[test]
fn waypoint_replay_reproduces_the_live_commands_bit_for_bit() {
    let dir_guard = common::TestDir::new("dds-replay-wp");
    let dir = dir_guard.path().to_path_buf();
    common::write_waypoint_models(&dir);
    let params = dir.join("params.yaml");
    let text = format!(
        "waypoint:\n  ros__parameters:\n    model_dir: {}\n    tolerance_m: 0.25\n",
        dir.display()
    );
    std::fs::write(&params, text).expect("params");
    let recording = record_live(&dir, "waypoint", &params, "40", 0);
    let replayed = replay(&dir, &recording, "waypoint", &params);
    let n = assert_bit_for_bit(&recording, &replayed, "waypoint");
    eprintln!("waypoint: {n} recorded commands equal the replay's bit for bit");
}

#[test]
fn nmpc_expert_replay_reproduces_the_live_commands_bit_for_bit() {
    let dir_guard = common::TestDir::new("dds-replay-nmpc");
    let dir = dir_guard.path().to_path_buf();
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        "nmpc_expert:\n  ros__parameters:\n    config: baseline\n",
    )
    .expect("params");
    let recording = record_live(&dir, "nmpc_expert", &params, "12", 1);
    let replayed = replay(&dir, &recording, "nmpc_expert", &params);
    let n = assert_bit_for_bit(&recording, &replayed, "nmpc_expert");
    eprintln!("nmpc_expert: {n} recorded commands equal the replay's bit for bit");
}
