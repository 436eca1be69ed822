//! A synthetic under-canopy run written as a bag, for the tests that replay one (`replay.rs`,
//! `aarch64_qemu.rs`): two rows of "stalks" either side of the robot, IMU and odometry, and
//! optionally the "recorded node": the pipeline run at its own tick times (37 ms after each
//! cloud, as a live node's clock would fall), written as /cmd_vel and /phantom/status the way
//! the recorder stores a live run.
// Each test binary that includes this file uses part of it.
#![allow(dead_code)]
use std::path::Path;

use phantom_bag::{BagWriter, QosProfile, WriterSettings};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::PointCloud2;
use phantom_msgs::{Header, Imu, Odometry, StringMsg, Time, Twist, Vector3};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};

/// The bags' start time, ns.
pub const T0: u64 = 1_700_000_000_000_000_000;
/// A millisecond, ns.
pub const MS: u64 = 1_000_000;

/// The models the recorded node ran (LPC, realistic sizes, seed 11).
pub fn fixture() -> Fixture {
    Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 11)
}

/// Two rows of "stalks" either side of the robot, drifting sideways with k so grids differ.
pub fn cloud(k: u64, stamp_ns: u64) -> PointCloud2 {
    let mut pts = Vec::new();
    let shift = 0.02 * (k % 15) as f32;
    for i in 0..400 {
        let x = 0.2 + 0.0035 * i as f32;
        for (side, y) in [(-1.0f32, -0.38), (1.0, 0.38)] {
            for z in [0.1f32, 0.4] {
                pts.push(LivoxPoint {
                    x,
                    y: y + shift * side.signum() * 0.5 + 0.01 * ((i * 7 % 5) as f32),
                    z,
                    intensity: 10.0,
                    tag: 0,
                    line: (i % 4) as u8,
                    timestamp: 0.0,
                });
            }
        }
    }
    let header = Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: "livox_frame".into(),
    };
    livox_cloud(header, &pts)
}

/// What a synthetic bag holds.
pub struct BagSpec {
    /// Length, s.
    pub seconds: u64,
    /// Write IMU samples.
    pub with_imu: bool,
    /// Record the simulated live node's /cmd_vel and /phantom/status.
    pub with_live: bool,
    /// Clouds missing in this window (ms from the start): a sensor dropout.
    pub cloud_gap_ms: Option<(u64, u64)>,
}

/// Writes a bag of `seconds` of clouds (10 Hz), IMU (100 Hz), odometry (50 Hz), and, with
/// `with_live`, the commands of the pipeline ticking at 10 Hz on its own phase.
pub fn write_bag(path: &Path, spec: &BagSpec) {
    let mut w = BagWriter::create(path, WriterSettings::default()).expect("writer");
    let sensor = [QosProfile::sensor_data()];
    w.add_topic::<PointCloud2>("/livox/lidar", &sensor)
        .expect("topic");
    if spec.with_imu {
        w.add_topic::<Imu>("/bno055/imu", &sensor).expect("topic");
    }
    w.add_topic::<Odometry>("/dlio/odom_node/odom", &sensor)
        .expect("topic");
    let settings = GridPolicySettings::default();
    let config = settings.policy_config(Task::UNDER_CANOPY).expect("config");
    let f = fixture();
    let policy =
        Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &config).expect("policy");
    let mut live =
        GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, policy).expect("pipeline");
    // Events on a 1 ms grid: clouds at 0, 100, ...; ticks at 37, 137, ... (after inputs).
    for ms in 0..spec.seconds * 1000 {
        let t = T0 + ms * MS;
        let in_gap = spec.cloud_gap_ms.is_some_and(|(a, b)| ms >= a && ms < b);
        if ms % 100 == 0 && !in_gap {
            // The cloud's stamp is its scan start, 5 ms before it arrives.
            let c = cloud(ms / 100, t - 5 * MS);
            w.write("/livox/lidar", &c, t, t - 5 * MS).expect("cloud");
            live.on_cloud(&c, t).expect("live cloud");
        }
        if ms % 10 == 3 && spec.with_imu {
            let imu = Imu {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: "imu".into(),
                },
                ..Imu::default()
            };
            w.write("/bno055/imu", &imu, t, t).expect("imu");
            live.on_imu(&imu, t).expect("live imu");
        }
        if ms % 20 == 7 {
            let mut odom = Odometry::default();
            odom.header.stamp = Time::from_nanos(t);
            odom.pose.pose.position.x = ms as f64 * 5e-4;
            w.write("/dlio/odom_node/odom", &odom, t, t).expect("odom");
            live.on_odom(&odom, t);
        }
        if ms % 100 == 37 && spec.with_live {
            let (cycle, _) = live.tick(t);
            let twist = Twist {
                linear: Vector3 {
                    x: cycle.cmd.v_m_s,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: cycle.cmd.omega_rad_s,
                },
            };
            // The recorder receives the command 2 ms after the tick.
            w.write("/cmd_vel", &twist, t + 2 * MS, t + 2 * MS)
                .expect("cmd");
            let status = serde_json::json!({
                "t_ns": t,
                "grid_stamp_ns": cycle.grid_stamp_ns,
                "cmd": [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            });
            w.write(
                "/phantom/status",
                &StringMsg {
                    data: status.to_string(),
                },
                t + 2 * MS,
                t + 2 * MS,
            )
            .expect("status");
        }
    }
    w.finish().expect("finish");
}
