//! `phantom replay` speed on a field-sized recording, against the floor any replay pays.
//!
//!   cargo bench -p phantom --bench replay
//!
//! The bag: 60 s as the `record` node stores a live run — a 20,000-point Livox cloud at 10 Hz
//! (520 KB each), IMU at 200 Hz, odometry at 100 Hz, and the live node's /cmd_vel at 10 Hz —
//! written with the recorder's defaults (zstd chunks). Then, in one run:
//! - the floor: the same bag read and copied raw into an uncompressed bag (what a replay does
//!   besides running the pipeline; no pipeline can replay faster than this);
//! - `phantom replay --node under_canopy` with the bundled model (models/under_canopy and
//!   params/under_canopy.yaml, a 3 × 24 × 24 grid), the command a user runs;
//! - the same with a deployment-size model (3 × 64 × 64 grid, 12288-256-256-8 encoder).
//!
//! Each replay's real-time factor is the command's own figure (bag seconds over the wall time
//! of its replay pass); the ratio to the floor says how much of it the pipeline costs.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use phantom_bag::{
    BagReader, BagWriter, ChunkCompression, Filter, QosProfile, RawTopic, WriterSettings,
};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Imu, Odometry, PointCloud2, Time, Twist, Vector3};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::Variant;

/// Seconds of recording and rounds at the figure's budget; 5 s and one round under
/// `PHANTOM_FIGURE_BUDGET=small` (`phantom figures --check`: the block's shape, not its numbers).
fn budget() -> (u64, usize) {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        (5, 1)
    } else {
        (60, 3)
    }
}
const T0: u64 = 1_700_000_000_000_000_000;
const MS: u64 = 1_000_000;
const POINTS: usize = 20_000;

/// xorshift: deterministic noise without a dependency.
struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A scan between two crop rows (as tests/python/dds_under_canopy_peer.py sends): half the
/// points on each row at ±0.38 m with 3 cm noise, over ±1.5 m ahead and behind, stems 0.9 m tall.
fn cloud(rng: &mut Rng, k: u64, stamp_ns: u64) -> PointCloud2 {
    let points: Vec<LivoxPoint> = (0..POINTS)
        .map(|i| {
            let row = if rng.unit() < 0.5 { 0.38 } else { -0.38 };
            LivoxPoint {
                x: -1.5 + 3.0 * rng.unit(),
                y: row + 0.06 * (rng.unit() - 0.5) + 0.002 * (k % 20) as f32,
                z: -0.4 + 1.3 * rng.unit(),
                intensity: (255.0 * rng.unit()).floor(),
                tag: 0,
                line: (i % 4) as u8,
                timestamp: (stamp_ns + i as u64 * 5_000) as f64,
            }
        })
        .collect();
    livox_cloud(
        Header {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: "livox_frame".into(),
        },
        &points,
    )
}

fn header(t: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t),
        frame_id: frame.into(),
    }
}

fn write_recording(path: &Path) {
    let mut w = BagWriter::create(path, WriterSettings::default()).unwrap();
    let sensor = [QosProfile::sensor_data()];
    w.add_topic::<PointCloud2>("/livox/lidar", &sensor).unwrap();
    w.add_topic::<Imu>("/bno055/imu", &sensor).unwrap();
    w.add_topic::<Odometry>("/dlio/odom_node/odom", &sensor)
        .unwrap();
    w.add_topic::<Twist>("/cmd_vel", &[QosProfile::reliable()])
        .unwrap();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for ms in 0..budget().0 * 1000 {
        let t = T0 + ms * MS;
        // Receive times as a recorder sees them: the cloud arrives 12 ms after its stamp.
        if ms % 100 == 0 {
            w.write(
                "/livox/lidar",
                &cloud(&mut rng, ms / 100, t),
                t + 12 * MS,
                t,
            )
            .unwrap();
        }
        if ms % 5 == 0 {
            let imu = Imu {
                header: header(t, "imu_link"),
                orientation: phantom_msgs::Quaternion {
                    w: 1.0,
                    ..Default::default()
                },
                linear_acceleration: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 9.81,
                },
                ..Imu::default()
            };
            w.write("/bno055/imu", &imu, t + MS / 2, t).unwrap();
        }
        if ms % 10 == 0 {
            let mut odom = Odometry {
                header: header(t, "odom"),
                child_frame_id: "base_link".into(),
                ..Odometry::default()
            };
            odom.pose.pose.position.x = ms as f64 * 1e-3 * 0.5;
            odom.pose.pose.orientation.w = 1.0;
            odom.twist.twist.linear.x = 0.5;
            w.write("/dlio/odom_node/odom", &odom, t + MS, t).unwrap();
        }
        // The live node's command, 37 ms after each cloud (its own clock phase).
        if ms % 100 == 37 {
            let cmd = Twist {
                linear: Vector3 {
                    x: 0.5,
                    y: 0.0,
                    z: 0.0,
                },
                ..Twist::default()
            };
            w.write("/cmd_vel", &cmd, t, t).unwrap();
        }
    }
    w.finish().unwrap();
}

/// Reads every message and writes it raw into an uncompressed bag: a replay's I/O floor.
fn copy_floor(input: &Path, out: &Path) -> f64 {
    let started = Instant::now();
    let reader = BagReader::open(input).unwrap();
    let settings = WriterSettings {
        compression: ChunkCompression::None,
        ..WriterSettings::default()
    };
    let mut w = BagWriter::create(out, settings).unwrap();
    let mut ids = std::collections::BTreeMap::new();
    for m in reader.messages_tolerant(Filter::all()).unwrap() {
        let m = m.unwrap();
        let id = *ids.entry(m.channel.id).or_insert_with(|| {
            let c = &m.channel;
            w.add_raw_topic(RawTopic::copy_of(c)).unwrap()
        });
        w.write_raw(id, m.data(), m.log_time, m.publish_time)
            .unwrap();
    }
    w.finish().unwrap();
    started.elapsed().as_secs_f64()
}

/// Runs `phantom replay` and returns (real-time factor, its summary line).
fn replay(bag: &Path, out: &Path, extra: &[&str]) -> (f64, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .arg("replay")
        .arg(bag)
        .args(["--node", "under_canopy", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "phantom replay failed:\n{stderr}");
    let line = stderr
        .lines()
        .find(|l| l.contains("real time"))
        .unwrap_or_else(|| panic!("no timing line in:\n{stderr}"))
        .to_owned();
    // "... in W s: F× real time; ..."
    let factor = line
        .split("× real time")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no factor in {line:?}"));
    (factor, line)
}

fn main() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    // PHANTOM_BENCH_DIR keeps the bag and outputs there (for profiling); else a temp dir.
    let temp = tempfile::tempdir().unwrap();
    let dir_path =
        std::env::var_os("PHANTOM_BENCH_DIR").map_or_else(|| temp.path().to_owned(), PathBuf::from);
    std::fs::create_dir_all(&dir_path).unwrap();
    let dir = dir_path.as_path();
    let bag = dir.join("recording.mcap");
    write_recording(&bag);
    let size = std::fs::metadata(&bag).unwrap().len();
    // The conditions on stderr: stdout is the README's figure (`phantom figures`).
    eprintln!(
        "recording: {} s, {POINTS}-point cloud 10 Hz, IMU 200 Hz, odometry 100 Hz, /cmd_vel 10 Hz; {:.1} MB (zstd)",
        budget().0,
        size as f64 / 1e6
    );

    // A deployment-size model: the 3 × 64 × 64 grid the node defaults to.
    let big = dir.join("deployment_model");
    std::fs::create_dir_all(&big).unwrap();
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 7);
    std::fs::write(big.join("encoder.onnx"), fixture.encoder_bytes()).unwrap();
    std::fs::write(big.join("decoder.onnx"), fixture.decoder_bytes()).unwrap();
    let big_params = dir.join("deployment.yaml");
    std::fs::write(
        &big_params,
        "under_canopy:\n  ros__parameters:\n    model_dir: unused\n",
    )
    .unwrap();

    let params = repo.join("params/under_canopy.yaml");
    let models = repo.join("models/under_canopy");
    let params = params.to_str().unwrap();
    let models = models.to_str().unwrap();
    let big_params = big_params.to_str().unwrap();
    let big = big.to_str().unwrap();
    let out = dir.join("out.mcap");
    // Three rounds, interleaved, so drifting machine load hits every row alike; best of three.
    let (mut floor, mut bundled, mut deploy) =
        (f64::MAX, (0.0, String::new()), (0.0, String::new()));
    for _ in 0..budget().1 {
        floor = floor.min(copy_floor(&bag, &out));
        let r = replay(&bag, &out, &["--params", params, "--model", models]);
        if r.0 > bundled.0 {
            bundled = r;
        }
        let r = replay(&bag, &out, &["--params", big_params, "--model", big]);
        if r.0 > deploy.0 {
            deploy = r;
        }
    }
    let floor_factor = budget().0 as f64 / floor;
    println!(
        "floor (read + raw copy, uncompressed out): {floor:.3} s -> {floor_factor:.1}× real time"
    );
    println!("bundled model (3×24×24):      {}", bundled.1);
    println!("deployment size (3×64×64):    {}", deploy.1);
    println!(
        "replay / floor speed: bundled {:.2}, deployment size {:.2} (goal: bundled ≥ 50× real time)",
        bundled.0 / floor_factor,
        deploy.0 / floor_factor
    );
}
