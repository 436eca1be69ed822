//! CDR decode + validated view of a 20,000-point Livox cloud, and an x, y, z pass over it, each
//! as a ratio to a `memcpy` of the same payload in the same run (memory bandwidth is the floor).
//!
//! `cargo bench -p phantom_msgs --bench cloud`. The three measurements are interleaved round by
//! round and the median round is reported, so drift on a shared machine hits all three alike.
use std::hint::black_box;
use std::time::Instant;

use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, PointCloud2, RosMessage, Time};

const POINTS: usize = 20_000;
/// Rounds at the figure's budget; 5 under `PHANTOM_FIGURE_BUDGET=small` (`phantom figures
/// --check`: the table's shape, not its numbers).
fn rounds() -> usize {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        5
    } else {
        301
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

fn main() {
    let points: Vec<LivoxPoint> = (0..POINTS)
        .map(|i| {
            let a = i as f32 * 1e-3;
            LivoxPoint {
                x: a.cos() * 5.0,
                y: a.sin() * 5.0,
                z: 0.3,
                intensity: 7.0,
                tag: 0x10,
                line: (i % 4) as u8,
                timestamp: 1.7e18 + i as f64,
            }
        })
        .collect();
    let cloud = livox_cloud(
        Header {
            stamp: Time { sec: 1, nanosec: 5 },
            frame_id: "livox_frame".into(),
        },
        &points,
    );
    let payload = cloud.to_cdr().expect("encode");
    let mut copy = vec![0u8; payload.len()];
    let decoded = PointCloud2::from_cdr(&payload).expect("decode");

    let (mut memcpy, mut decode_view, mut xyz_pass) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..rounds() {
        memcpy.push(time(|| {
            copy.copy_from_slice(black_box(&payload));
            black_box(&mut copy);
        }));
        decode_view.push(time(|| {
            let msg = PointCloud2::from_cdr(black_box(&payload)).expect("decode");
            let view = msg.view().expect("view");
            black_box(view.xyz().expect("xyz"));
            black_box(&msg);
        }));
        xyz_pass.push(time(|| {
            let view = black_box(&decoded).view().expect("view");
            let xyz = view.xyz().expect("xyz");
            let mut acc = [0f32; 3];
            xyz.for_each(|[x, y, z]| {
                acc[0] += x;
                acc[1] += y;
                acc[2] += z;
            });
            black_box(acc);
        }));
    }
    let (m, d, x) = (median(memcpy), median(decode_view), median(xyz_pass));
    println!(
        "cloud: {POINTS} Livox points, {} bytes of CDR; median of {} rounds × {REPS}",
        payload.len(),
        rounds()
    );
    println!("memcpy              {:8.1} µs   1.00×", m * 1e6);
    println!(
        "decode + view       {:8.1} µs   {:.2}× memcpy (goal ≤ 1.5×)",
        d * 1e6,
        d / m
    );
    println!(
        "x, y, z pass        {:8.1} µs   {:.2}× memcpy (goal ≤ 3×)",
        x * 1e6,
        x / m
    );
}
