//! Replay equals live for the two nodes that do not drive: the `twin` (commands in, odometry
//! and IMU out) and the `record`er (its bag from the same inputs). Each test runs its own live
//! run on its own `ROS_DOMAIN_ID`: a `record` node records, the `twin` is started without
//! autostart, and `tests/python/twin_driver.py` (rclpy, Fast DDS) activates it once the
//! recorder is matched (the recording holds the twin from its first tick) and drives it over
//! `/cmd_vel`, pausing so the twin's command timeout acts.
//!
//! - twin: `phantom replay --node twin` of that recording must give every recorded odometry
//!   and IMU message again, the same CDR bytes at the same stamp; the negative control, a
//!   twin with another yaw-rate gain, must not.
//! - record: `phantom replay --node record` of the recorder's bag must write the same bag
//!   (channels, and in file order every message's topic, sequence, log and publish times and
//!   payload bytes); the negative control, the recording with one odometry value changed by
//!   one ulp, must differ from the live bag in exactly that message.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use phantom_bag::{BagReader, BagWriter, Filter, RawTopic, ReadMode, WriterSettings};
use phantom_msgs::{Imu, Odometry, RosMessage};

const RECORDED: &str = "record:\n  ros__parameters:\n    output: {out}\n    split_duration_s: 0.0\n    topics:\n      /cmd_vel: geometry_msgs/msg/Twist\n      /dlio/odom_node/odom: nav_msgs/msg/Odometry\n      /bno055/imu: sensor_msgs/msg/Imu\n      /phantom/twin/status: std_msgs/msg/String\n";

/// The twin of the live run (explicit, so live and replay cannot read different files).
const TWIN: &str = "twin:\n  ros__parameters:\n    effects: [velocity_limit, omega_gain, first_order_lag, acceleration_limit]\n    omega_gain:\n      gain: {gain}\n";

/// A domain of this test's own.
fn domain(offset: u32) -> u32 {
    30 + (std::process::id() + offset) % 190
}

fn twin_params(dir: &Path, name: &str, gain: f64) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, TWIN.replace("{gain}", &gain.to_string())).expect("twin params");
    path
}

/// SIGINT to `child`, then its exit, which must be clean.
fn stop(mut child: Child, what: &str) {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    assert!(child.wait().expect("exit").success(), "{what} failed");
}

/// Records a live run of the twin with `twin_params` driven by the rclpy peer; returns the
/// recording and the record parameters.
fn record_twin_run(dir: &Path, twin_params: &Path, offset: u32) -> (PathBuf, PathBuf) {
    let recording = dir.join("live.mcap");
    let record_params = dir.join("record.yaml");
    let text = RECORDED.replace("{out}", &recording.display().to_string());
    std::fs::write(&record_params, text).expect("record params");
    let recorder = common::start_record(&record_params, domain(offset), &dir.join("record.log"));
    let domain = domain(offset).to_string();
    let twin = Command::new(common::exe("twin"))
        .args(["--ros-args", "-p", "autostart:=false", "--params-file"])
        .arg(twin_params)
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(std::fs::File::create(dir.join("twin.log")).expect("twin log"))
        .spawn()
        .expect("start twin");
    let out = dir.join("driver.json");
    let status = Command::new(common::python())
        .arg(common::repo().join("tests/python/twin_driver.py"))
        .arg(&out)
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::null())
        .status()
        .expect("driver");
    assert!(status.success(), "the driver failed");
    stop(twin, "twin");
    stop(recorder, "record");
    (recording, record_params)
}

/// The CDR payloads of `topic` (Odometry or Imu, by `stamp`) by header stamp.
fn by_stamp(bag: &Path, topic: &str, stamp: fn(&[u8]) -> u64) -> BTreeMap<u64, Vec<u8>> {
    let reader = BagReader::open(bag).expect("bag");
    let msgs = reader.messages(Filter::topics([topic])).expect("messages");
    msgs.map(|m| {
        let m = m.expect("message");
        (stamp(m.data()), m.data().to_vec())
    })
    .collect()
}

fn odom_stamp(cdr: &[u8]) -> u64 {
    Odometry::from_cdr(cdr)
        .expect("odometry")
        .header
        .stamp
        .as_nanos()
}

fn imu_stamp(cdr: &[u8]) -> u64 {
    Imu::from_cdr(cdr).expect("imu").header.stamp.as_nanos()
}

/// How many recorded messages of `recorded` the replayed ones give again byte for byte.
fn identical(recorded: &BTreeMap<u64, Vec<u8>>, replayed: &BTreeMap<u64, Vec<u8>>) -> usize {
    recorded
        .iter()
        .filter(|(t, b)| replayed.get(t) == Some(b))
        .count()
}

/// Replays `recording` as the twin of `params`; how many of its (odometry, IMU) messages come
/// again bit for bit, and how many were recorded.
fn replay_twin(dir: &Path, recording: &Path, params: &Path, extra: &[&Path]) -> [[usize; 2]; 2] {
    let out = dir.join("replay.mcap");
    let log = common::replay_ok(recording, "twin", params, &out, extra);
    eprintln!("{log}");
    let odom = by_stamp(recording, "/dlio/odom_node/odom", odom_stamp);
    let imu = by_stamp(recording, "/bno055/imu", imu_stamp);
    let r_odom = by_stamp(&out, "/phantom/replay/odom", odom_stamp);
    let r_imu = by_stamp(&out, "/phantom/replay/imu", imu_stamp);
    [
        [identical(&odom, &r_odom), odom.len()],
        [identical(&imu, &r_imu), imu.len()],
    ]
}

/// A live run in a folder of test `name`'s own, on domain `offset`: the folder, the twin's
/// parameters, the recording and the record parameters.
fn live_run(name: &str, offset: u32) -> (common::TestDir, PathBuf, PathBuf, PathBuf) {
    let dir = common::TestDir::new(name);
    let params = twin_params(dir.path(), "twin.yaml", 0.8);
    let (recording, record_params) = record_twin_run(dir.path(), &params, offset);
    (dir, params, recording, record_params)
}

#[test]
fn twin_replay_reproduces_the_live_odometry_and_imu_bit_for_bit() {
    let (dir_guard, params, recording, _) = live_run("dds-replay-twin", 0);
    let dir = dir_guard.path().to_path_buf();
    let odom = by_stamp(&recording, "/dlio/odom_node/odom", odom_stamp);
    let moved = odom.values().map(|b| {
        let p = Odometry::from_cdr(b).expect("odometry").pose.pose.position;
        p.x.hypot(p.y)
    });
    assert!(moved.fold(0.0, f64::max) > 1.0, "the twin never drove");
    let [[same_odom, n_odom], [same_imu, n_imu]] = replay_twin(&dir, &recording, &params, &[]);
    // 6 s of driving and the waits around it at 50 Hz.
    assert!(n_odom > 300, "only {n_odom} odometry messages recorded");
    assert_eq!(
        same_odom, n_odom,
        "odometry: {same_odom} of {n_odom} identical"
    );
    assert_eq!(same_imu, n_imu, "imu: {same_imu} of {n_imu} identical");
    eprintln!("twin: {same_odom} of {n_odom} odometry and {same_imu} of {n_imu} IMU identical");
    // Negative control: another yaw-rate gain, the same commands and ticks.
    let other = twin_params(&dir, "other.yaml", 0.9);
    let [[odom_other, _], [imu_other, _]] = replay_twin(&dir, &recording, &other, &[]);
    assert!(
        odom_other < n_odom / 2 && imu_other < n_imu / 2,
        "a twin with another gain gave {odom_other} of {n_odom} odometry, {imu_other} of \
         {n_imu} IMU identical"
    );
    eprintln!("twin, gain 0.9: {odom_other} of {n_odom} odometry identical");
}

/// A bag's channels by topic (all but the id) and its messages in file order (topic,
/// sequence, log time, publish time, payload).
type Bag = (
    BTreeMap<String, RawTopic>,
    Vec<(String, u32, u64, u64, Vec<u8>)>,
);

fn read_bag(path: &Path) -> Bag {
    let reader = BagReader::open(path).expect("bag");
    let msgs = reader
        .scan(Filter::all(), ReadMode::Strict)
        .expect("messages")
        .map(|m| {
            let m = m.expect("message");
            let data = m.data().to_vec();
            (
                m.topic().to_owned(),
                m.sequence,
                m.log_time,
                m.publish_time,
                data,
            )
        })
        .collect();
    let channels = reader
        .channels()
        .map(|c| (c.topic.clone(), RawTopic::copy_of(c)))
        .collect();
    (channels, msgs)
}

/// `bag` copied to `out` with the x of odometry message `k` one ulp larger.
fn tamper(bag: &Path, out: &Path, k: usize) {
    let reader = BagReader::open(bag).expect("bag");
    let mut w = BagWriter::create(out, WriterSettings::default()).expect("copy");
    let mut ids = BTreeMap::new();
    let mut odom_seen = 0;
    for m in reader
        .scan(Filter::all(), ReadMode::Strict)
        .expect("messages")
    {
        let m = m.expect("message");
        let id = *ids.entry(m.topic().to_owned()).or_insert_with(|| {
            w.add_raw_topic(RawTopic::copy_of(&m.channel))
                .expect("topic")
        });
        let mut data = m.data().to_vec();
        if m.topic() == "/dlio/odom_node/odom" {
            if odom_seen == k {
                let mut o: Odometry = m.decode().expect("odometry");
                o.pose.pose.position.x = f64::from_bits(o.pose.pose.position.x.to_bits() + 1);
                data = o.to_cdr().expect("cdr");
            }
            odom_seen += 1;
        }
        w.write_raw(id, &data, m.log_time, m.publish_time)
            .expect("write");
    }
    w.finish().expect("finish");
}

#[test]
fn record_replay_writes_the_live_recorders_bag_again() {
    let (dir_guard, _, recording, record_params) = live_run("dds-replay-record", 1);
    let dir = dir_guard.path().to_path_buf();
    let out = dir.join("replay.mcap");
    eprintln!(
        "{}",
        common::replay_ok(&recording, "record", &record_params, &out, &[])
    );
    let (live_channels, live) = read_bag(&recording);
    let (channels, replayed) = read_bag(&out);
    assert_eq!(channels, live_channels, "the channels");
    assert!(live.len() > 1000, "only {} messages recorded", live.len());
    let differ: Vec<usize> = (0..live.len().max(replayed.len()))
        .filter(|&i| live.get(i) != replayed.get(i))
        .collect();
    assert!(
        differ.is_empty(),
        "{} of {} messages differ (first at {:?})",
        differ.len(),
        live.len(),
        differ.first()
    );
    let topics: std::collections::BTreeSet<&str> = live.iter().map(|m| m.0.as_str()).collect();
    assert_eq!(topics.len(), 4, "recorded topics: {topics:?}");
    eprintln!(
        "record: {} of {} messages identical on {} channels",
        live.len(),
        live.len(),
        channels.len()
    );
    // Negative control: one ulp in one odometry message of the input.
    let tampered = dir.join("tampered.mcap");
    tamper(&recording, &tampered, 100);
    let out2 = dir.join("replay_tampered.mcap");
    let log = common::replay_ok(&tampered, "record", &record_params, &out2, &[]);
    let (_, replayed) = read_bag(&out2);
    let differ: Vec<usize> = (0..live.len())
        .filter(|&i| live.get(i) != replayed.get(i))
        .collect();
    assert_eq!(differ.len(), 1, "the tampered input: {differ:?}");
    assert_eq!(live[differ[0]].0, "/dlio/odom_node/odom");
    assert!(log.contains("messages identical"), "{log}");
    eprintln!(
        "record, one ulp changed: {} of {} identical",
        live.len() - 1,
        live.len()
    );
}
