//! `phantom replay` end to end, on bags written here: determinism (two replays, same bytes and
//! the same report.json), reproduction of a recorded node's commands when the bag holds its
//! statuses, damaged and truncated bags, and a bag missing a needed topic.
//!
//! The "recorded node" here is the pipeline run at its own tick times
//! (`support/synthetic_run.rs`); replays of runs recorded from the live nodes over DDS are in
//! `dds_under_canopy.rs` and `dds_replay_nodes.rs`.
#[path = "support/synthetic_run.rs"]
mod synthetic_run;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use phantom_bag::{BagReader, BagWriter, QosProfile, WriterSettings};
use phantom_msgs::Imu;
use phantom_msgs::PointCloud2;
use serde_json::Value;
use synthetic_run::{cloud, fixture, write_bag, BagSpec, MS, T0};

fn write_models(dir: &Path) -> PathBuf {
    let f = fixture();
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("models dir");
    std::fs::write(models.join("encoder.onnx"), f.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), f.decoder_bytes()).expect("decoder");
    models
}

fn replay(bag: &Path, models: &Path, out: &Path, report: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phantom"))
        .arg("replay")
        .arg(bag)
        .args(["--node", "under_canopy", "--model"])
        .arg(models)
        .arg("--out")
        .arg(out)
        .arg("--report")
        .arg(report)
        .args(extra)
        .output()
        .expect("run phantom replay")
}

fn ok(o: &Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "phantom replay failed:\n{stderr}");
    stderr
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).expect("read json")).expect("json")
}

#[test]
fn replay_is_deterministic_and_reproduces_the_recorded_node() {
    let dir = tempfile::tempdir().expect("tmp");
    let models = write_models(dir.path());
    let bag = dir.path().join("run.mcap");
    write_bag(
        &bag,
        &BagSpec {
            seconds: 4,
            with_imu: true,
            with_live: true,
            cloud_gap_ms: Some((2000, 2600)),
        },
    );
    // Same file name in two folders: the rosbag2 metadata record names the file.
    for d in ["a", "b"] {
        std::fs::create_dir_all(dir.path().join(d)).expect("out dir");
    }
    let (out_a, out_b) = (dir.path().join("a/out.mcap"), dir.path().join("b/out.mcap"));
    let (rep_a, rep_b) = (dir.path().join("ra"), dir.path().join("rb"));
    let stderr = ok(&replay(&bag, &models, &out_a, &rep_a, &[]));
    assert!(stderr.contains("× real time"), "{stderr}");
    ok(&replay(&bag, &models, &out_b, &rep_b, &[]));

    // Determinism: byte-identical bags (the writer's header is constant too) and reports.
    let (a, b) = (
        std::fs::read(&out_a).expect("a"),
        std::fs::read(&out_b).expect("b"),
    );
    assert!(
        a == b,
        "output bags differ ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    let ja = std::fs::read(rep_a.join("report.json")).expect("report a");
    assert_eq!(
        ja,
        std::fs::read(rep_b.join("report.json")).expect("report b")
    );

    let r = json(&rep_a.join("report.json"));
    assert_eq!(r["schedule"]["kind"], "recorded_status");
    // 40 recorded ticks, each reproduced bit for bit.
    let ag = &r["agreement"];
    assert_eq!(ag["pairs"], 40, "{r:#}");
    assert_eq!(ag["identical"], 40, "{r:#}");
    assert_eq!(ag["rmse_v_m_s"], 0.0);
    assert_eq!(r["live_check"]["cmd_mismatches"], 0);
    assert_eq!(r["live_check"]["grid_stamp_mismatches"], 0);
    // The 600 ms cloud dropout: one gap on the cloud topic, and zeroed (stale) ticks.
    let cloud = r["inputs"]
        .as_array()
        .expect("inputs")
        .iter()
        .find(|i| i["topic"] == "/livox/lidar")
        .expect("cloud stats");
    assert_eq!(cloud["gaps"], 1);
    assert!((cloud["largest_gap_s"].as_f64().expect("gap") - 0.7).abs() < 1e-9);
    assert!(r["zeroed_ticks"].as_u64().expect("zeroed") >= 3, "{r:#}");
    assert!(!r["stale_events"].as_array().expect("events").is_empty());

    // The pictures and the page.
    for png in [
        "v.png",
        "omega.png",
        "hist_v.png",
        "hist_omega.png",
        "trajectory.png",
        "compute.png",
    ] {
        let bytes = std::fs::read(rep_a.join(png)).expect(png);
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is not a PNG");
    }
    let html = std::fs::read_to_string(rep_a.join("report.html")).expect("html");
    assert!(html.contains("v.png") && html.contains("RMSE"));

    // The output bag holds the inputs and the replayed outputs.
    let reader = phantom_bag::BagReader::open(&out_a).expect("open output");
    let topics: Vec<String> = reader.channels().map(|c| c.topic.clone()).collect();
    for t in [
        "/livox/lidar",
        "/cmd_vel",
        "/phantom/replay/cmd_vel",
        "/phantom/replay/grid",
        "/phantom/replay/status",
    ] {
        assert!(topics.iter().any(|x| x == t), "{t} missing from {topics:?}");
    }

    // Without the recorded tick times, a fixed grid cannot land on the live phase: the
    // commands are close but not all identical. This is why the schedule prefers the statuses.
    let rep_c = dir.path().join("rc");
    ok(&replay(
        &bag,
        &models,
        &dir.path().join("c.mcap"),
        &rep_c,
        &["--fixed-rate"],
    ));
    let rc = json(&rep_c.join("report.json"));
    assert_eq!(rc["schedule"]["kind"], "fixed_rate");
}

#[test]
fn a_truncated_bag_replays_up_to_the_damage_and_says_where() {
    let dir = tempfile::tempdir().expect("tmp");
    let models = write_models(dir.path());
    let bag = dir.path().join("run.mcap");
    write_bag(
        &bag,
        &BagSpec {
            seconds: 3,
            with_imu: true,
            with_live: true,
            cloud_gap_ms: None,
        },
    );
    let bytes = std::fs::read(&bag).expect("bag");
    let damaged = |name: &str, damaged: &[u8]| {
        let path = dir.path().join(format!("{name}.mcap"));
        std::fs::write(&path, damaged).expect("damaged bag");
        let rep = dir.path().join(format!("{name}-report"));
        let out = dir.path().join(format!("{name}-out.mcap"));
        let stderr = ok(&replay(&path, &models, &out, &rep, &[]));
        (path, stderr, json(&rep.join("report.json")))
    };
    let xored = |range: std::ops::Range<usize>| {
        let mut bad = bytes.clone();
        bad[range].iter_mut().for_each(|b| *b ^= 0x5a);
        bad
    };
    let (_, stderr, r) = damaged("cut", &bytes[..bytes.len() * 6 / 10]);
    assert!(
        stderr.contains("warning") && stderr.contains("cut.mcap"),
        "{stderr}"
    );
    let damage = r["damage"].as_array().expect("damage");
    assert!(!damage.is_empty(), "{r:#}");
    let ticks = r["ticks"].as_u64().expect("ticks");
    assert!(
        ticks > 5 && ticks < 30,
        "{ticks} ticks from 60% of a 30-tick bag"
    );
    // What was replayed before the damage still matches the recorded node.
    assert_eq!(r["agreement"]["identical"], r["agreement"]["pairs"]);

    // Garbage in the middle of a chunk's compressed records (the bag's chunk index says where
    // its chunks are): that chunk is skipped, named by its byte, and the rest replays.
    let chunks = {
        let reader = BagReader::open(&bag).expect("open");
        let mut c: Vec<(u64, u64)> = reader
            .mcap_summary()
            .expect("finished bag")
            .chunk_indexes
            .iter()
            .map(|c| (c.chunk_start_offset, c.chunk_length))
            .collect();
        c.sort_unstable();
        c
    };
    assert!(chunks.len() >= 3, "{chunks:?}");
    let (start, len) = chunks[chunks.len() / 2];
    let mid = usize::try_from(start + len / 2).expect("offset");
    let (_, stderr, r2) = damaged("corrupt", &xored(mid..mid + 64));
    assert!(
        stderr.contains(&format!("chunk at byte {start}")),
        "{stderr}"
    );
    assert_eq!(r2["damage"].as_array().expect("d").len(), 1, "{r2:#}");
    let ticks2 = r2["ticks"].as_u64().expect("ticks");
    assert!(
        ticks2 > 10 && ticks2 < 30,
        "{ticks2} ticks with one of three chunks lost"
    );

    // Garbage in a message index (between chunks): the indexed read never needs it, so the
    // replay is whole and identical, and it says which bytes it did not read; a verifying
    // read names the damaged index.
    let index_at = usize::try_from(start + len).expect("offset");
    assert_eq!(bytes[index_at], 0x07, "a message index follows the chunk");
    let (bad_index, stderr, r3) = damaged("bad_index", &xored(index_at + 30..index_at + 46));
    assert!(
        stderr.contains("message-index records were not read"),
        "{stderr}"
    );
    assert!(r3["damage"].as_array().expect("d").is_empty(), "{r3:#}");
    assert_eq!(r3["agreement"]["identical"], 30, "{r3:#}");
    assert_eq!(r3["unchecked"].as_array().expect("unchecked").len(), 1);
    let info = std::process::Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["bag", "info", "--verify"])
        .arg(&bad_index)
        .output()
        .expect("bag info");
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        text.contains(&format!("damaged message index at byte {index_at}")),
        "{text}"
    );
}

/// `phantom bag echo BAG | head`: the reader goes away after a few lines; the command ends by
/// SIGPIPE as a Unix filter does, without a panic on the closed pipe.
#[test]
fn bag_echo_into_a_closed_pipe_ends_quietly() {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt;
    let bag = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bags/under_canopy.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["bag", "echo"])
        .arg(&bag)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("bag echo");
    let mut first = [0u8; 256];
    child
        .stdout
        .take()
        .expect("stdout")
        .read_exact(&mut first)
        .expect("the first lines");
    let out = child.wait_with_output().expect("bag echo ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "{:?} {stderr}",
        out.status
    );
}

#[test]
fn a_bag_without_the_imu_fails_at_once_naming_the_topic() {
    let dir = tempfile::tempdir().expect("tmp");
    let models = write_models(dir.path());
    let bag = dir.path().join("no_imu.mcap");
    write_bag(
        &bag,
        &BagSpec {
            seconds: 1,
            with_imu: false,
            with_live: false,
            cloud_gap_ms: None,
        },
    );
    let out = dir.path().join("o.mcap");
    let o = replay(&bag, &models, &out, &dir.path().join("r"), &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("/bno055/imu") && stderr.contains("under_canopy"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing is written before the check");
}

#[test]
fn a_bag_without_odometry_fails_for_the_route_nodes_naming_the_topic() {
    // The waypoint node and the NMPC expert steer by odometry: a bag of clouds and IMU alone
    // (an under-canopy sensor log) cannot be replayed through them.
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("no_odom.mcap");
    let mut w = BagWriter::create(&bag, WriterSettings::default()).expect("writer");
    let sensor = [QosProfile::sensor_data()];
    w.add_topic::<PointCloud2>("/livox/lidar", &sensor)
        .expect("topic");
    w.add_topic::<Imu>("/bno055/imu", &sensor).expect("topic");
    for k in 0..5 {
        let t = T0 + k * 100 * MS;
        w.write("/livox/lidar", &cloud(k, t), t, t).expect("cloud");
        w.write("/bno055/imu", &Imu::default(), t, t).expect("imu");
    }
    w.finish().expect("finish");
    for node in ["waypoint", "nmpc_expert"] {
        let out = dir.path().join(format!("{node}.mcap"));
        let o = Command::new(env!("CARGO_BIN_EXE_phantom"))
            .arg("replay")
            .arg(&bag)
            .args(["--node", node, "--out"])
            .arg(&out)
            .output()
            .expect("run phantom replay");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{node}: {stderr}");
        assert!(
            stderr.contains("no topic /dlio/odom_node/odom") && stderr.contains(node),
            "{node}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{node}: {stderr}");
        assert!(!out.exists(), "{node}: nothing is written before the check");
    }
}
