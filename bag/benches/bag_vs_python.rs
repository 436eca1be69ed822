//! Bag write/read speed against the Python `mcap` writer and reader, in one run on the same data:
//! 60 s of a 20,000-point Livox cloud at 10 Hz, IMU at 200 Hz and odometry at 100 Hz.
//!
//! `cargo bench -p phantom_bag --bench bag_vs_python` (needs the venv: tests/setup_python.sh).
//! Both sides write the same CDR payloads with the same zstd chunking (768 KiB chunks, zstd's
//! default level) and read back every message in log-time order. Recording cost is the CPU time
//! of writing the 60 s (process user + system time) divided by 60 s.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use phantom_bag::{BagReader, BagWriter, Filter, QosProfile, RawTopic, WriterSettings};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Imu, Odometry, Quaternion, RosMessage, Time, Vector3};

/// Seconds of data at the figure's budget; 2 under `PHANTOM_FIGURE_BUDGET=small` (`phantom
/// figures --check`: the block's shape, not its numbers).
fn seconds() -> u64 {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        2
    } else {
        60
    }
}

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn header(t: u64, frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: (t / 1_000_000_000) as i32,
            nanosec: (t % 1_000_000_000) as u32,
        },
        frame_id: frame.into(),
    }
}

/// (topic index, log time, publish time, payload), in log-time order.
fn data() -> Vec<(u8, u64, u64, Vec<u8>)> {
    let t0 = 1_700_000_000_000_000_000u64;
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let mut out = Vec::new();
    // 1 ms ticks over 60 s: cloud every 100, odom every 10, IMU every 5.
    for ms in 0..seconds() * 1000 {
        let t = t0 + ms * 1_000_000;
        if ms % 100 == 0 {
            // A plausible scan: points on rings at 1..30 m with noise, as a Mid-360 sees rows.
            let points: Vec<LivoxPoint> = (0..20_000)
                .map(|k| {
                    let a = k as f32 * 0.0031 + rng.f() * 0.001;
                    let r = 1.0 + 29.0 * rng.f();
                    LivoxPoint {
                        x: r * a.cos(),
                        y: r * a.sin(),
                        z: -0.3 + rng.f(),
                        intensity: (rng.f() * 255.0).floor(),
                        tag: 0,
                        line: (k % 4) as u8,
                        timestamp: (t + k as u64 * 5_000) as f64,
                    }
                })
                .collect();
            let cloud = livox_cloud(header(t, "livox_frame"), &points);
            out.push((0, t + 2_000_000, t, cloud.to_cdr().unwrap()));
        }
        if ms % 5 == 0 {
            let imu = Imu {
                header: header(t, "imu_link"),
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: rng.f() as f64,
                    w: 1.0,
                },
                angular_velocity: Vector3 {
                    x: rng.f() as f64,
                    y: 0.0,
                    z: 0.1,
                },
                linear_acceleration: Vector3 {
                    x: 0.1,
                    y: rng.f() as f64,
                    z: 9.81,
                },
                ..Imu::default()
            };
            out.push((1, t + 300_000, t, imu.to_cdr().unwrap()));
        }
        if ms % 10 == 0 {
            let mut odom = Odometry {
                header: header(t, "odom"),
                child_frame_id: "base_link".into(),
                ..Odometry::default()
            };
            odom.pose.pose.position.x = ms as f64 * 1e-3 * 0.6;
            odom.twist.twist.linear.x = 0.6;
            out.push((2, t + 800_000, t, odom.to_cdr().unwrap()));
        }
    }
    out.sort_by_key(|m| m.1);
    out
}

/// Process CPU time (user + system), seconds, from /proc (10 ms ticks).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or_default();
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|s| s.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn main() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = std::env::var_os("PHANTOM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo.join(".venv/bin/python"));
    assert!(
        python.exists(),
        "{} missing: run tests/setup_python.sh",
        python.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let msgs = data();
    let bytes: usize = msgs.iter().map(|m| m.3.len()).sum();
    println!(
        "data: {} messages, {:.1} MB of CDR, {} s (cloud 10 Hz x 20000 pts, IMU 200 Hz, odom 100 Hz)",
        msgs.len(),
        bytes as f64 / 1e6,
        seconds()
    );
    let settings = WriterSettings::default();
    let topics = [
        RawTopic::of::<phantom_msgs::PointCloud2>("/livox/lidar", &[QosProfile::sensor_data()])
            .unwrap(),
        RawTopic::of::<Imu>("/bno055/imu", &[QosProfile::sensor_data()]).unwrap(),
        RawTopic::of::<Odometry>("/dlio/odom_node/odom", &[QosProfile::reliable()]).unwrap(),
    ];

    // Ours: write.
    let ours = dir.path().join("ours.mcap");
    let (c0, w0) = (cpu_s(), Instant::now());
    let mut w = BagWriter::create(&ours, settings.clone()).unwrap();
    let ids: Vec<_> = topics
        .iter()
        .map(|t| w.add_raw_topic(t.clone()).unwrap())
        .collect();
    for (t, log, publish, data) in &msgs {
        w.write_raw(ids[*t as usize], data, *log, *publish).unwrap();
    }
    w.finish().unwrap();
    let write_s = w0.elapsed().as_secs_f64();
    let write_cpu = cpu_s() - c0;

    // Ours: read everything in log-time order.
    let r0 = Instant::now();
    let reader = BagReader::open(&ours).unwrap();
    let (mut n, mut total) = (0usize, 0usize);
    for m in reader.messages(Filter::all()).unwrap() {
        let m = m.unwrap();
        n += 1;
        total += m.data().len();
    }
    let read_s = r0.elapsed().as_secs_f64();
    assert_eq!((n, total), (msgs.len(), bytes));

    // Ours without compression: the format handling alone, zstd's share removed.
    let ours_raw = dir.path().join("ours_uncompressed.mcap");
    let raw_settings = WriterSettings {
        compression: phantom_bag::ChunkCompression::None,
        ..settings.clone()
    };
    let w0 = Instant::now();
    let mut w = BagWriter::create(&ours_raw, raw_settings).unwrap();
    let ids: Vec<_> = topics
        .iter()
        .map(|t| w.add_raw_topic(t.clone()).unwrap())
        .collect();
    for (t, log, publish, data) in &msgs {
        w.write_raw(ids[*t as usize], data, *log, *publish).unwrap();
    }
    w.finish().unwrap();
    let write_raw_s = w0.elapsed().as_secs_f64();
    let r0 = Instant::now();
    let reader = BagReader::open(&ours_raw).unwrap();
    let mut n_raw = 0;
    for m in reader.messages(Filter::all()).unwrap() {
        n_raw += usize::from(!m.unwrap().data().is_empty());
    }
    let read_raw_s = r0.elapsed().as_secs_f64();
    assert_eq!(n_raw, msgs.len());

    // Python: same payloads.
    let payload_path = dir.path().join("payloads.bin");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&payload_path).unwrap());
    let header = serde_json::json!({
        "chunk_size": settings.chunk_size_bytes,
        "topics": topics.iter().map(|t| serde_json::json!({
            "name": t.name, "type": t.type_name,
            "definition": String::from_utf8_lossy(&t.schema_data),
            "qos": t.metadata["offered_qos_profiles"], "hash": t.metadata["topic_type_hash"],
        })).collect::<Vec<_>>(),
    });
    writeln!(f, "{header}").unwrap();
    for (t, log, publish, data) in &msgs {
        f.write_all(&[*t]).unwrap();
        f.write_all(&log.to_le_bytes()).unwrap();
        f.write_all(&publish.to_le_bytes()).unwrap();
        f.write_all(&(data.len() as u32).to_le_bytes()).unwrap();
        f.write_all(data).unwrap();
    }
    f.flush().unwrap();
    drop(f);
    let py_bag = dir.path().join("python.mcap");
    let out = std::process::Command::new(&python)
        .arg(repo.join("tests/python/bag_bench.py"))
        .args([&payload_path, &py_bag, &ours, &ours_raw])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let py_write = py["write"].as_f64().unwrap();
    let py_read = py["read_phantom"].as_f64().unwrap();
    let py_read_own = py["read_own"].as_f64().unwrap();

    let size =
        |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!(
        "bag size: ours {:.1} MB, python {:.1} MB",
        size(&ours),
        size(&py_bag)
    );
    println!(
        "write: phantom {:.3} s, python mcap {:.3} s -> {:.1}x",
        write_s,
        py_write,
        py_write / write_s
    );
    println!(
        "read:  phantom {:.3} s, python mcap {:.3} s (its own bag {:.3} s) -> {:.1}x",
        read_s,
        py_read,
        py_read_own,
        py_read / read_s
    );
    let py_write_raw = py["write_uncompressed"].as_f64().unwrap();
    let py_read_raw = py["read_phantom_uncompressed"].as_f64().unwrap();
    println!(
        "uncompressed (format handling only): write phantom {:.3} s vs python {:.3} s -> {:.1}x; read phantom {:.3} s vs python {:.3} s -> {:.1}x",
        write_raw_s, py_write_raw, py_write_raw / write_raw_s, read_raw_s, py_read_raw, py_read_raw / read_raw_s
    );
    println!(
        "recording at real time: {:.3} s CPU for {} s of data = {:.2}% of one core",
        write_cpu,
        seconds(),
        100.0 * write_cpu / seconds() as f64
    );
}
