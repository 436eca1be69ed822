//! The 20,000-point Livox cloud the cycle bench (`benches/cycle.rs`) and the instruction-count
//! example (`examples/cycles.rs`) both run on, so their figures are of the same input: points
//! spread over ±1.5 m and −0.4…0.8 m in height, four scan lines, stamped at 10 s.
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, PointCloud2, Time};

/// The cloud.
pub fn bench_cloud() -> PointCloud2 {
    let points: Vec<LivoxPoint> = (0..20_000u32)
        .map(|i| {
            let f = i as f32;
            LivoxPoint {
                x: (f * 0.37).sin() * 1.5,
                y: (f * 0.11).cos() * 1.5,
                z: (f * 0.05).sin() * 0.6 + 0.2,
                intensity: 9.0,
                tag: 0,
                line: (i % 4) as u8,
                timestamp: 1.7e18 + f64::from(i),
            }
        })
        .collect();
    livox_cloud(
        Header {
            stamp: Time {
                sec: 10,
                nanosec: 0,
            },
            frame_id: "livox_frame".into(),
        },
        &points,
    )
}
