//! Whole Stage II PPO runs (rollouts in the twin, GAE, the update epochs) on each network
//! backend, in one run: wall time per environment step of `--backend native` and
//! `--backend candle` on the same task, seed and budget, and the ratio. What a training
//! actually spends, where `nn_vs_candle` times one network step alone.
//!
//! The controller is a Stage I one of the bundled size (4-d latent, decoder `[4, 128, 128, 2]`)
//! with random weights: the time does not depend on what the decoder learned.
//!
//! `cargo bench -p phantom_train --bench stage2_backend [-- STEPS_WAYPOINT STEPS_GRID]`
use std::time::Instant;

mod common;

use common::{stage2_args, write_controller};
use phantom_train::ppo;

/// Seconds per environment step of one run.
fn run(root: &std::path::Path, ctrl: &str, task: &str, steps: usize, backend: &str) -> f64 {
    let out = root.join(format!("{task}-{backend}"));
    let args = stage2_args(task, ctrl, &out, steps, &["--backend", backend]);
    let t = Instant::now();
    ppo::run(&args).expect("stage2");
    t.elapsed().as_secs_f64() / steps as f64
}

fn main() {
    let argv: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    // Default: 4 PPO iterations of 16 envs × 128 steps on each task.
    let (wp, grid) = (
        argv.first().copied().unwrap_or(8192),
        argv.get(1).copied().unwrap_or(8192),
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let ctrl = dir.path().join("stage1");
    write_controller(&ctrl);
    let ctrl = ctrl.to_str().unwrap_or_default().to_string();
    println!(
        "Stage II PPO, default settings, per environment step (candle on {} thread(s)):",
        candle_threads()
    );
    for t in phantom_policy::Task::ALL {
        let (task, steps) = (t.spec().cli_name, if t.has_grid() { grid } else { wp });
        let native = run(dir.path(), &ctrl, task, steps, "native");
        let candle = run(dir.path(), &ctrl, task, steps, "candle");
        println!(
            "  {task:<13} {steps:>6} steps: native {:7.1} µs, candle {:7.1} µs, candle / native = {:.2}",
            native * 1e6,
            candle * 1e6,
            candle / native
        );
    }
}

fn candle_threads() -> String {
    std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| {
        std::thread::available_parallelism()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into())
    })
}
