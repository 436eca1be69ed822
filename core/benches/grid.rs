//! Grid build from a 20,000-point Livox cloud (already decoded: the CDR decode is
//! `phantom_msgs`'s bench), as a ratio to a `memcpy` of the cloud's 520 KB point payload in
//! the same run (memory bandwidth is the floor any per-point pass competes with).
//!
//! `cargo bench -p phantom_core --bench grid`. The measurements are interleaved round by
//! round and the median round is reported, so drift on a shared machine hits both alike.
use std::hint::black_box;
use std::time::Instant;

use phantom_core::grid::{GridBuilder, GridSettings};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Quaternion, Time};

const POINTS: usize = 20_000;
/// Rounds at the figure's budget; 5 under `PHANTOM_FIGURE_BUDGET=small` (`phantom figures
/// --check`: the table's shape, not its numbers).
fn rounds() -> usize {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        5
    } else {
        201
    }
}
const REPS: usize = 20;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    for _ in 0..REPS {
        f();
    }
    t.elapsed().as_secs_f64() / REPS as f64
}

/// A Mid-360-like scan: four laser lines at -7°..52° elevation swept over 360°, ranges
/// 0.2..12 m, 1% no-return (0, 0, 0) points as the driver sends them.
fn scan() -> Vec<LivoxPoint> {
    (0..POINTS)
        .map(|i| {
            let az = i as f32 * 0.618_034 * std::f32::consts::TAU;
            let el = [-0.12f32, 0.2, 0.5, 0.9][i % 4];
            let r = 0.2 + 11.8 * ((i * 7919) % 1000) as f32 / 1000.0;
            let (x, y, z) = if i % 100 == 0 {
                (0.0, 0.0, 0.0)
            } else {
                (
                    r * el.cos() * az.cos(),
                    r * el.cos() * az.sin(),
                    r * el.sin() - 0.4,
                )
            };
            LivoxPoint {
                x,
                y,
                z,
                intensity: 20.0,
                tag: 0x10,
                line: (i % 4) as u8,
                timestamp: 1.7e18 + i as f64 * 5e3,
            }
        })
        .collect()
}

fn main() {
    let cloud = livox_cloud(
        Header {
            stamp: Time { sec: 1, nanosec: 5 },
            frame_id: "livox_frame".into(),
        },
        &scan(),
    );
    let mut copy = vec![0u8; cloud.data.len()];
    let mut builder = GridBuilder::new(GridSettings::default()).expect("default settings");
    // A slightly tilted robot, so the levelling product is not the identity.
    let imu = Quaternion {
        x: 0.02,
        y: -0.05,
        z: 0.3,
        w: (1.0f64 - 0.02 * 0.02 - 0.05 * 0.05 - 0.3 * 0.3).sqrt(),
    };
    let levelling = builder.levelling_from_imu(&imu).expect("unit quaternion");
    let mut obs = vec![0f32; builder.grid().observation_len()];

    let (mut memcpy, mut xyz_pass, mut build, mut build_obs) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds() {
        memcpy.push(time(|| {
            copy.copy_from_slice(black_box(&cloud.data));
            black_box(&mut copy);
        }));
        xyz_pass.push(time(|| {
            let view = black_box(&cloud).view().expect("view");
            let mut acc = [0f32; 3];
            view.xyz().expect("xyz").for_each(|[x, y, z]| {
                acc[0] += x;
                acc[1] += y;
                acc[2] += z;
            });
            black_box(acc);
        }));
        build.push(time(|| {
            let g = builder
                .build_from_cloud(black_box(&cloud), &levelling, 1)
                .expect("valid cloud");
            black_box(g.stats());
        }));
        build_obs.push(time(|| {
            let g = builder
                .build_from_cloud(black_box(&cloud), &levelling, 1)
                .expect("valid cloud");
            g.write_observation(&mut obs).expect("length");
            black_box(&obs);
        }));
    }
    let stats = *builder.grid().stats();
    let (m, x, b, o) = (
        median(memcpy),
        median(xyz_pass),
        median(build),
        median(build_obs),
    );
    println!(
        "grid bench: {POINTS} Livox points ({} KB payload), {} bands × {}×{} cells, {} inserted",
        cloud.data.len() / 1000,
        builder.grid().bands(),
        builder.grid().cells_x(),
        builder.grid().cells_y(),
        stats.inserted
    );
    println!("  memcpy of payload          {:9.1} µs  (1.00×)", m * 1e6);
    println!(
        "  x, y, z read pass (floor)  {:9.1} µs  ({:.2}× memcpy)",
        x * 1e6,
        x / m
    );
    println!(
        "  grid build                 {:9.1} µs  ({:.2}× memcpy)",
        b * 1e6,
        b / m
    );
    println!(
        "  grid build + observation   {:9.1} µs  ({:.2}× memcpy; per-cycle budget 1000 µs)",
        o * 1e6,
        o / m
    );
}
