//! Per-cycle compute of the under-canopy pipeline (grid from a 20,000-point Livox cloud, then
//! encoder + decoder + safety) as a ratio to a memcpy of the cloud payload, and, over DDS, the
//! end-to-end latency (rclpy publishes the cloud → rclpy receives the answer) of `under_canopy`
//! against an rclpy relay that only republishes, with the node's peak resident memory.
//!
//! `cargo bench -p phantom --bench cycle` (add `-- --no-dds` for the in-process part only).
//! Under `PHANTOM_FIGURE_BUDGET=small` (`phantom figures --check`: the README figure's shape,
//! not its numbers) 20 in-process cycles and 30 clouds a latency run instead of 200 and 150.
#[path = "common/bench_cloud.rs"]
mod bench_cloud;

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use phantom_msgs::RosMessage;
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// In-process cycles at the figure's budget; 20 under `PHANTOM_FIGURE_BUDGET=small`.
fn rounds() -> usize {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        20
    } else {
        200
    }
}

fn in_process(fixture: &Fixture) {
    let cloud = bench_cloud::bench_cloud();
    let payload = cloud.to_cdr().expect("encode");
    let mut copy = vec![0u8; payload.len()];
    let settings = GridPolicySettings::default();
    let config = settings.policy_config(Task::UNDER_CANOPY).expect("config");
    let policy = Policy::from_bytes(&fixture.encoder_bytes(), &fixture.decoder_bytes(), &config)
        .expect("policy");
    let mut pipeline =
        GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, policy).expect("pipeline");
    let (mut memcpy, mut cycle) = (Vec::new(), Vec::new());
    let mut t_ns = 10_000_000_000u64;
    for _ in 0..rounds() {
        let t = Instant::now();
        for _ in 0..10 {
            copy.copy_from_slice(black_box(&payload));
            black_box(&mut copy);
        }
        memcpy.push(t.elapsed().as_secs_f64() / 10.0);
        let t = Instant::now();
        pipeline.on_cloud(black_box(&cloud), t_ns).expect("cloud");
        black_box(pipeline.tick(t_ns));
        cycle.push(t.elapsed().as_secs_f64());
        t_ns += 100_000_000;
    }
    let (m, c) = (median(memcpy), median(cycle));
    println!("per-cycle compute (grid 3x64x64 from 20k points + LPC encoder 12288-256-256-8 + decoder + safety)");
    println!("  memcpy of the 520 KB cloud  {:8.1} µs   1.00×", m * 1e6);
    println!(
        "  grid + policy + safety      {:8.1} µs   {:.1}× memcpy (goal ≤ 1 ms)",
        c * 1e6,
        c / m
    );
}

fn over_dds(fixture: &Fixture) {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = std::env::var_os("PHANTOM_PYTHON")
        .map_or_else(|| repo.join(".venv/bin/python"), PathBuf::from);
    // Removed when the bench ends (the models, params and the peer's reports).
    let dir_guard = tempfile::Builder::new()
        .prefix("phantom-latency-")
        .tempdir()
        .expect("dir");
    let dir = dir_guard.path().to_path_buf();
    std::fs::write(dir.join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(dir.join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        format!("under_canopy:\n  ros__parameters:\n    model_dir: {}\n    tick_on_cloud: true\n    publish_grid: false\n", dir.display()),
    )
    .expect("params");
    // The node's default model (models/phantom, params/under_canopy.yaml); the node takes the
    // grid from the model.
    let bundled = dir.join("bundled.yaml");
    std::fs::write(
        &bundled,
        format!("under_canopy:\n  ros__parameters:\n    model_dir: {}\n    tick_on_cloud: true\n    publish_grid: false\n", repo.join("models/phantom").display()),
    )
    .expect("params");
    let mut results = Vec::new();
    for (i, (mode, params)) in [("relay", &params), ("node", &params), ("node", &bundled)]
        .into_iter()
        .enumerate()
    {
        let out = dir.join(format!("{i}-{mode}.json"));
        let status = Command::new(&python)
            .arg(repo.join("tests/python/latency_peer.py"))
            .arg(mode)
            .arg(&out)
            .arg(env!("CARGO_BIN_EXE_under_canopy"))
            .arg(params)
            .env(
                "ROS_DOMAIN_ID",
                (150 + i as u32 + std::process::id() % 40).to_string(),
            )
            .status()
            .expect("latency peer");
        assert!(status.success(), "latency peer ({mode}) failed");
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&out).expect("out")).expect("json");
        results.push(r);
    }
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    let (relay, node, small) = (&results[0], &results[1], &results[2]);
    println!("end-to-end latency, rclpy cloud publish → rclpy receives the answer (20k-point cloud, 10 Hz)");
    println!(
        "  rclpy relay      p50 {:6.2} ms  p99 {:6.2} ms  ({} of {} answered)",
        f(relay, "p50_ms"),
        f(relay, "p99_ms"),
        relay["answered"],
        relay["sent"]
    );
    println!(
        "  under_canopy     p50 {:6.2} ms  p99 {:6.2} ms  ({} of {} answered)",
        f(node, "p50_ms"),
        f(node, "p99_ms"),
        node["answered"],
        node["sent"]
    );
    println!(
        "  ratio            p50 {:.2}×  p99 {:.2}× the relay (goal p99 ≤ 1.5×)",
        f(node, "p50_ms") / f(relay, "p50_ms"),
        f(node, "p99_ms") / f(relay, "p99_ms")
    );
    println!(
        "  under_canopy peak RSS {:.1} MB (VmHWM; goal ≤ 50 MB)",
        f(node, "peak_rss_kib") / 1024.0
    );
    println!(
        "  with the default model (models/phantom, its 3x24x24 grid): p50 {:6.2} ms  p99 {:6.2} ms  ({} of {} answered), peak RSS {:.1} MB",
        f(small, "p50_ms"),
        f(small, "p99_ms"),
        small["answered"],
        small["sent"],
        f(small, "peak_rss_kib") / 1024.0
    );
}

fn main() {
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 7);
    in_process(&fixture);
    if !std::env::args().any(|a| a == "--no-dds") {
        over_dds(&fixture);
    }
}
