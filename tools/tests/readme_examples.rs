//! The README's examples on the bundled bags (`bags/`), run as the README writes them: each
//! command below must be a line of the README's "Example bags" block, and runs through the
//! built `phantom` from a scratch folder that sees the checkout's `bags/` (a symlink), so its
//! relative outputs land there. The block's `phantom train` line runs `phantom-train`, so its
//! test is the training crate's (train/tests/readme_examples.rs).
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::{repo, TestDir};
use std::path::Path;
use std::process::{Command, Output};

use phantom_bag::{BagReader, Filter};
use phantom_msgs::livox_cloud::{livox_fields, LIVOX_POINT_STEP};
use phantom_msgs::PointCloud2;
use serde_json::Value;

const BAG_INFO: &str = "phantom bag info bags/under_canopy.mcap";
const REPLAY: &str = "phantom replay bags/under_canopy.mcap --node under_canopy --out replay.mcap --report replay_report";
const REPLAY_NMPC: &str = "phantom replay bags/nmpc_live.mcap --node nmpc_expert --out nmpc_replay.mcap --report nmpc_report";
const REPLAY_TWIN: &str =
    "phantom replay bags/twin_live.mcap --node twin --out twin_replay.mcap --report twin_report";
const REPLAY_RECORD: &str =
    "phantom replay bags/twin_live.mcap --node record --out record_replay.mcap";
const SYSID: &str =
    "phantom sysid bags/sysid_grass.mcap --json sysid_report.json --out twin_calibrated.yaml";

/// The lines of the README's "Example bags" code block.
fn readme_block() -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let section = text
        .split("\n## Example bags (`bags/`)\n")
        .nth(1)
        .expect("README has a section \"Example bags (`bags/`)\"");
    let block = section
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("\n```").next())
        .expect("the section has a ```sh block");
    block.lines().map(str::to_owned).collect()
}

/// Runs `command` (a README line starting with `phantom `) in a scratch folder that links the
/// checkout's `bags/`.
fn run(name: &str, command: &str) -> (TestDir, Output) {
    assert!(
        readme_block().iter().any(|l| l == command),
        "the README's example block lacks the line `{command}`"
    );
    let dir = TestDir::new(name);
    std::os::unix::fs::symlink(repo().join("bags"), dir.path().join("bags")).expect("symlink");
    let args: Vec<&str> = command.split_whitespace().collect();
    assert_eq!(args[0], "phantom");
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .current_dir(dir.path())
        .args(&args[1..])
        .output()
        .expect("run phantom");
    assert!(
        out.status.success(),
        "`{command}` failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (dir, out)
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(
        &std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .expect("json")
}

#[test]
fn bag_info_lists_the_under_canopy_run() {
    let (_dir, out) = run("readme-bag-info", BAG_INFO);
    let stdout = String::from_utf8_lossy(&out.stdout);
    for (topic, ty) in [
        ("/livox/lidar", "sensor_msgs/msg/PointCloud2"),
        ("/bno055/imu", "sensor_msgs/msg/Imu"),
        ("/dlio/odom_node/odom", "nav_msgs/msg/Odometry"),
        ("/cmd_vel", "geometry_msgs/msg/Twist"),
        ("/phantom/status", "std_msgs/msg/String"),
    ] {
        assert!(
            stdout.contains(&format!("Topic: {topic} | Type: {ty} |")),
            "{topic} missing:\n{stdout}"
        );
    }
    // Full Livox clouds: 20,000 points each in the driver's `xfer_format: 0` layout.
    let reader = BagReader::open(repo().join("bags/under_canopy.mcap")).expect("open");
    let mut clouds = 0;
    for m in reader
        .messages(Filter::topics(["/livox/lidar"]))
        .expect("read")
    {
        let c: PointCloud2 = m.expect("message").decode().expect("cloud");
        assert_eq!((c.height, c.width), (1, 20_000));
        assert_eq!(c.point_step, LIVOX_POINT_STEP);
        assert_eq!(c.fields, livox_fields());
        assert_eq!(c.data.len(), 20_000 * LIVOX_POINT_STEP as usize);
        clouds += 1;
    }
    assert!(clouds >= 20, "{clouds} clouds");
}

#[test]
fn replay_reproduces_the_recorded_commands_bit_for_bit() {
    let (dir, _) = run("readme-replay", REPLAY);
    assert!(dir.path().join("replay.mcap").exists());
    let r = json(&dir.path().join("replay_report/report.json"));
    let a = &r["agreement"];
    let pairs = a["pairs"].as_u64().expect("pairs");
    assert!(pairs >= 20, "{a}");
    assert_eq!(a["identical"].as_u64(), Some(pairs), "{a}");
    let lc = &r["live_check"];
    assert_eq!(lc["statuses"].as_u64(), Some(pairs), "{lc}");
    assert_eq!(lc["grid_stamp_mismatches"], 0, "{lc}");
    assert_eq!(lc["cmd_mismatches"], 0, "{lc}");
    assert_eq!(r["input_errors"], 0, "{r}");
    assert_eq!(r["tick_errors"], 0, "{r}");
}

#[test]
fn the_nmpc_expert_replay_reproduces_its_live_ticks_bit_for_bit() {
    let (dir, _) = run("readme-replay-nmpc", REPLAY_NMPC);
    let r = json(&dir.path().join("nmpc_report/report.json"));
    let lc = &r["live_check"];
    // The README: 39 ticks, each replayed as the node computed it.
    assert_eq!(lc["statuses"], 39, "{lc}");
    assert_eq!(lc["cmd_mismatches"], 0, "{lc}");
    // Every recorded command but the three zeros of the node's stop sequence (no tick).
    let a = &r["agreement"];
    assert_eq!(
        (a["pairs"].as_u64(), a["identical"].as_u64()),
        (Some(42), Some(39)),
        "{a}"
    );
    assert_eq!(r["input_errors"], 0, "{r}");
    let moving = BagReader::open(dir.path().join("nmpc_replay.mcap"))
        .expect("replay bag")
        .messages(Filter::topics(["/phantom/replay/cmd_vel"]))
        .expect("messages")
        .filter_map(|m| m.ok()?.decode::<phantom_msgs::Twist>().ok())
        .any(|t| t.linear.x > 0.5);
    assert!(moving, "the replayed NMPC never drove");
}

#[test]
fn twin_replay_gives_the_live_twins_odometry_and_imu_again() {
    let (dir, _) = run("readme-replay-twin", REPLAY_TWIN);
    let r = json(&dir.path().join("twin_report/report.json"));
    // The README: all 363 odometry and IMU messages, byte for byte, on the twin's own ticks.
    assert_eq!(r["schedule"], "status", "{r}");
    for topic in ["odom", "imu"] {
        let a = &r[topic];
        assert_eq!(
            (a["recorded"].as_u64(), a["identical"].as_u64()),
            (Some(363), Some(363)),
            "{topic}: {a}"
        );
    }
    assert_eq!(r["notes"], serde_json::json!([]), "{r}");
}

#[test]
fn record_replay_writes_the_recorders_bag_again() {
    let (_dir, out) = run("readme-replay-record", REPLAY_RECORD);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("1139 of 1139 messages identical")
            && stderr.contains("the replay wrote 1139); channels: the same"),
        "{stderr}"
    );
}

#[test]
fn sysid_calibrates_a_twin_from_the_field_like_bag() {
    let (dir, _) = run("readme-sysid", SYSID);
    let twin = std::fs::read_to_string(dir.path().join("twin_calibrated.yaml")).expect("twin");
    let doc: serde_norway::Value = serde_norway::from_str(&twin).expect("yaml");
    let effects = doc["twin"]["ros__parameters"]["effects"]
        .as_sequence()
        .expect("twin.ros__parameters.effects");
    assert!(!effects.is_empty(), "{twin}");
    let r = json(&dir.path().join("sysid_report.json"));
    let (before, after) = (
        r["error_before"]["pose_err"].as_f64().expect("before"),
        r["error_after"]["pose_err"].as_f64().expect("after"),
    );
    assert!(before > 3.0 * after, "pose error {before} -> {after}");
    let gain = r["effects"]
        .as_array()
        .expect("effects")
        .iter()
        .find(|e| e["name"] == "yaw_gain")
        .and_then(|e| e["params"]["gain"].as_f64())
        .expect("a yaw gain");
    let [lo, hi] = common::GRASS_YAW_GAIN_CI95;
    assert!(
        (lo..=hi).contains(&gain),
        "yaw gain {gain}, the README says [{lo}, {hi}]"
    );
}
