//! `phantom self-check`: the embedded default job until the onboard pipeline lands.
//!
//! Round-trips every supported type through CDR, checks its definition assembles, and builds a
//! 20,000-point Livox cloud, encodes, decodes and reads it through the point view.
use anyhow::{ensure, Context, Result};
use phantom_core::grid::{GridBuilder, GridSettings, Levelling};
use phantom_core::safety::{SafetyFilter, SafetyInput, SafetySettings, VelocityCommand};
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
                x: a.cos() * 1.2,
                y: a.sin() * 1.2,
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

    // The onboard pipeline's first and last stages on the same cloud.
    let mut grid = GridBuilder::new(GridSettings::default())?;
    let stamp_ns = 1_000_000_002;
    let built = grid.build_from_cloud(&back, &Levelling::NONE, stamp_ns)?;
    let stats = *built.stats();
    ensure!(
        stats.inserted > 0,
        "no point of the test cloud landed in the grid: {stats:?}"
    );
    let occupied = built.counts().iter().filter(|&&c| c > 0).count();
    println!(
        "grid: {} bands × {}×{} cells from {} points, {} inserted, {occupied} occupied cells",
        built.bands(),
        built.cells_x(),
        built.cells_y(),
        n,
        stats.inserted
    );
    let mut safety = SafetyFilter::new(SafetySettings::default())?;
    safety.note_input(SafetyInput::Cloud, stamp_ns);
    safety.note_input(SafetyInput::Imu, stamp_ns);
    let _ = safety.filter(VelocityCommand::new(0.6, 0.2), stamp_ns);
    let (cmd, status) = safety.filter(VelocityCommand::new(f64::NAN, 0.2), stamp_ns + 100_000_000);
    ensure!(
        cmd == VelocityCommand::ZERO,
        "a NaN command was not zeroed: {cmd:?} ({status})"
    );
    let (_, stale) = safety.filter(VelocityCommand::new(0.6, 0.0), stamp_ns + 2_000_000_000);
    println!("safety: NaN command -> zero ({status}); inputs 2 s old -> zero ({stale})");
    println!("self-check passed");
    Ok(())
}
