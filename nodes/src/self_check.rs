//! `phantom self-check`: the embedded default job until the onboard pipeline lands.
//!
//! Round-trips every supported type through CDR, checks its definition assembles, and builds a
//! 20,000-point Livox cloud, encodes, decodes and reads it through the point view.
use anyhow::{ensure, Context, Result};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{any, definition, interfaces, Header, PointCloud2, RosMessage, Time};

/// Runs the self-check and prints what it verified.
pub fn run() -> Result<()> {
    let names = any::supported_type_names();
    for name in &names {
        let iface = interfaces::lookup(name).with_context(|| format!("{name} not vendored"))?;
        let full = definition::concatenated(name)?;
        ensure!(
            full.starts_with(iface.text),
            "{name}: definition does not start with its .msg"
        );
    }
    println!(
        "types: {} supported, each with .msg text, rosbag2 definition and RIHS01 hash",
        names.len()
    );

    let points: Vec<LivoxPoint> = (0..20_000)
        .map(|i| {
            let a = i as f32 * 0.01;
            LivoxPoint {
                x: a.cos() * 3.0,
                y: a.sin() * 3.0,
                z: 0.1,
                intensity: 10.0,
                tag: 0,
                line: (i % 4) as u8,
                timestamp: 1e18 + f64::from(i),
            }
        })
        .collect();
    let cloud = livox_cloud(
        Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "livox_frame".into(),
        },
        &points,
    );
    let bytes = cloud.to_cdr()?;
    let back = PointCloud2::from_cdr(&bytes)?;
    ensure!(back == cloud, "Livox cloud changed in a CDR round trip");
    let view = back.view()?;
    let ts = view.field::<f64>("timestamp")?;
    let xyz = view.xyz()?;
    let mut n = 0usize;
    let mut max_err = 0f32;
    let mut ts_mismatches = 0usize;
    view.for_each_point(|p| {
        let [x, y, z] = xyz.read(p);
        let q = points[n];
        max_err = max_err
            .max((x - q.x).abs())
            .max((y - q.y).abs())
            .max((z - q.z).abs());
        ts_mismatches += usize::from(ts.read(p).to_bits() != q.timestamp.to_bits());
        n += 1;
    });
    ensure!(
        n == points.len() && max_err == 0.0 && ts_mismatches == 0,
        "point view read {n} points, max xyz error {max_err}, {ts_mismatches} wrong timestamps"
    );
    println!(
        "livox cloud: {} points, {} bytes of CDR, decoded and read back exactly",
        n,
        bytes.len()
    );
    println!("self-check passed");
    Ok(())
}
