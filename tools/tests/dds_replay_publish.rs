//! `phantom replay --publish` plays a bag on ROS 2: an rclpy subscriber on Fast DDS receives the
//! replayed 520 KB Livox clouds at 10 Hz whole when it uses `deploy/fastdds/large_messages.xml`
//! (a 4 MiB receive socket buffer), plus the IMU and `/clock`. Without the profile the same run
//! is measured and printed, not asserted (it depends on the kernel's default buffer).
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::repo;
use std::path::Path;
use std::process::{Command, Stdio};

use phantom_bag::{BagWriter, QosProfile, WriterSettings};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Imu, PointCloud2, Quaternion, Time};
use serde_json::Value;

const CLOUDS: u64 = 20;

fn write_bag(path: &Path) {
    let mut w = BagWriter::create(path, WriterSettings::default()).expect("bag");
    w.add_topic::<PointCloud2>("/livox/lidar", &[QosProfile::sensor_data()])
        .expect("topic");
    w.add_topic::<Imu>("/bno055/imu", &[QosProfile::sensor_data()])
        .expect("topic");
    let t0 = 1_700_000_000_000_000_000u64;
    for k in 0..CLOUDS * 10 {
        let t = t0 + k * 10_000_000;
        let header = |frame: &str| Header {
            stamp: Time::from_nanos(t),
            frame_id: frame.into(),
        };
        let imu = Imu {
            header: header("imu"),
            orientation: Quaternion::default(),
            ..Imu::default()
        };
        w.write("/bno055/imu", &imu, t, t).expect("imu");
        if k % 10 == 0 {
            let points: Vec<LivoxPoint> = (0..20_000)
                .map(|i| LivoxPoint {
                    x: i as f32 * 1e-4,
                    y: (k as f32).sin(),
                    z: 0.3,
                    intensity: 1.0,
                    tag: 0,
                    line: (i % 4) as u8,
                    timestamp: t as f64,
                })
                .collect();
            w.write(
                "/livox/lidar",
                &livox_cloud(header("livox_frame"), &points),
                t,
                t,
            )
            .expect("cloud");
        }
    }
    w.finish().expect("finish");
}

fn play(bag: &Path, dir: &Path, domain: u32, profile: Option<&Path>) -> Value {
    let python = common::python();
    let out = dir.join(format!("sub-{}.json", profile.is_some()));
    let mut sub = Command::new(python);
    sub.arg(repo().join("tests/python/replay_subscriber.py"))
        .arg(&out)
        .arg("8")
        .env("ROS_DOMAIN_ID", domain.to_string());
    if let Some(p) = profile {
        sub.env("FASTRTPS_DEFAULT_PROFILES_FILE", p)
            .env("FASTDDS_DEFAULT_PROFILES_FILE", p);
    }
    let mut sub = sub.spawn().expect("subscriber");
    std::thread::sleep(std::time::Duration::from_secs(1));
    let player = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["replay"])
        .arg(bag)
        .arg("--publish")
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stderr(Stdio::null())
        .status()
        .expect("player");
    assert!(player.success(), "phantom replay --publish failed");
    assert!(
        sub.wait().expect("subscriber").success(),
        "subscriber failed"
    );
    serde_json::from_slice(&std::fs::read(&out).expect("subscriber output")).expect("json")
}

#[test]
fn replayed_clouds_arrive_whole_at_an_rclpy_subscriber_with_the_large_message_profile() {
    let dir_guard = common::TestDir::new("dds-play");
    let dir = dir_guard.path().to_path_buf();
    let bag = dir.join("play.mcap");
    write_bag(&bag);
    let base = 70 + std::process::id() % 150;
    let without = play(&bag, &dir, base, None);
    let profile = repo().join("deploy/fastdds/large_messages.xml");
    let with = play(&bag, &dir, base + 1, Some(&profile));
    println!(
        "clouds whole without the profile: {} of {CLOUDS}; with it: {} of {CLOUDS}",
        without["clouds_whole"], with["clouds_whole"]
    );
    let whole = with["clouds_whole"].as_u64().unwrap_or(0);
    assert!(
        whole * 10 >= CLOUDS * 9,
        "with the large-message profile only {whole} of {CLOUDS} clouds arrived whole: {with}"
    );
    assert_eq!(with["clouds_other"], 0, "a cloud arrived damaged");
    assert!(
        with["imu"].as_u64().unwrap_or(0) >= CLOUDS * 10 * 9 / 10,
        "imu: {with}"
    );
    assert!(
        with["clock"].as_u64().unwrap_or(0) >= CLOUDS * 10 * 9 / 10,
        "/clock: {with}"
    );
    let last = with["last_clock_ns"].as_u64().unwrap_or(0);
    assert!(
        last >= 1_700_000_000_000_000_000 + (CLOUDS * 10 - 2) * 10_000_000,
        "/clock did not reach the bag's end: {last}"
    );
}
