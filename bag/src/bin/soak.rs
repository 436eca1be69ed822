//! `phantom-bag-soak BAG`: records synthetic IMU and Livox messages into BAG until killed.
//!
//! The SIGKILL test spawns this, lets it write for a while and kills it with `kill -9`: the
//! bag left behind must have all its complete chunks readable. Times are synthetic (5 ms
//! apart), so the content is known to the test; a short sleep keeps the file small.
use std::process::ExitCode;

use phantom_bag::{BagWriter, QosProfile, WriterSettings};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Imu, Time};

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: phantom-bag-soak BAG");
        return ExitCode::FAILURE;
    };
    match run(&path) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phantom-bag-soak: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(path: &str) -> Result<(), phantom_bag::BagError> {
    let settings = WriterSettings {
        chunk_size_bytes: 64 * 1024,
        max_chunk_duration_ns: Some(100_000_000),
        ..WriterSettings::default()
    };
    let mut w = BagWriter::create(path, settings)?;
    w.add_topic::<Imu>("/bno055/imu", &[QosProfile::sensor_data()])?;
    let points: Vec<LivoxPoint> = (0..500)
        .map(|k| LivoxPoint {
            x: k as f32 * 0.01,
            y: 1.0,
            z: -0.5,
            intensity: 10.0,
            tag: 0,
            line: (k % 4) as u8,
            timestamp: f64::from(k),
        })
        .collect();
    for i in 0u64.. {
        let t = 1_700_000_000_000_000_000 + i * 5_000_000;
        let stamp = Time {
            sec: (t / 1_000_000_000) as i32,
            nanosec: (t % 1_000_000_000) as u32,
        };
        let header = Header {
            stamp,
            frame_id: "imu_link".into(),
        };
        let imu = Imu {
            header: header.clone(),
            linear_acceleration: phantom_msgs::Vector3 {
                x: i as f64,
                y: 0.0,
                z: 9.81,
            },
            ..Imu::default()
        };
        w.write("/bno055/imu", &imu, t, t)?;
        if i % 20 == 0 {
            w.write("/livox/lidar", &livox_cloud(header, &points), t, t)?;
        }
        std::thread::sleep(std::time::Duration::from_micros(300));
    }
    w.finish().map(|_| ())
}
