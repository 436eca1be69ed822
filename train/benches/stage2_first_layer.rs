//! Whole Stage II runs on the grid tasks, in one run on the same machine: `--first-layer dense`
//! with the actor's and the critic's passes one after the other (the normalised rows through
//! the default backend: what Stage II ran before), `--first-layer sparse` (the raw rows'
//! nonzero entries, the normalisation folded into the layer) on one thread, and sparse with the
//! two networks' passes side by side on two threads (`--net-threads 2`, the default on two
//! cores). Prints whole-run env-steps/s of each (rollouts, GAE and the update epochs: what a
//! training spends), the ratios to dense, the share of nonzero inputs the sparse passes saw,
//! and the runs' last training success rates (the same networks: dense and sparse differ by
//! rounding, the thread count not at all).
//!
//! The controller is a Stage I one of the bundled size (4-d latent, decoder `[4, 128, 128, 2]`)
//! with random weights: the time does not depend on what the decoder learned.
//!
//! `cargo bench -p phantom_train --bench stage2_first_layer [-- STEPS]` (default 8192 steps
//! per run: 4 PPO iterations of 16 envs × 128 steps)
use std::time::Instant;

mod common;

use common::{stage2_args, write_controller};
use phantom_train::ppo;

struct Run {
    steps_per_s: f64,
    /// Share of the run's rollout + update time spent in the update epochs.
    update_share: f64,
    last_success: Option<f64>,
}

fn run(
    root: &std::path::Path,
    ctrl: &str,
    task: &str,
    steps: usize,
    config: usize,
    flags: &[&str],
) -> Run {
    let out = root.join(format!("{task}-{config}"));
    let _ = std::fs::remove_dir_all(&out);
    let args = stage2_args(task, ctrl, &out, steps, flags);
    let t = Instant::now();
    ppo::run(&args).expect("stage2");
    let wall = t.elapsed().as_secs_f64();
    let metrics = std::fs::read_to_string(out.join("metrics.jsonl")).expect("metrics");
    let lines: Vec<serde_json::Value> = metrics
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    let done = lines.len() * 16 * 128;
    let timings = std::fs::read_to_string(out.join("timings.jsonl")).expect("timings");
    let (mut rollout, mut update) = (0.0, 0.0);
    for l in timings.lines() {
        let t: serde_json::Value = serde_json::from_str(l).expect("json");
        rollout += t["rollout_s"].as_f64().expect("rollout_s");
        update += t["update_s"].as_f64().expect("update_s");
    }
    Run {
        steps_per_s: done as f64 / wall,
        update_share: update / (rollout + update),
        last_success: lines.last().and_then(|l| l["charts/success_rate"].as_f64()),
    }
}

/// Share of nonzero entries in a task's observations, over one short rollout of random
/// commands in fresh environments.
fn nonzero_share(task: phantom_policy::Task) -> f64 {
    let mut envs = phantom_train::tasks::VecEnv::new(task, 16, 1, |_| {});
    let (mut nz, mut all) = (0usize, 0usize);
    for _ in 0..64 {
        nz += envs.obs.iter().filter(|v| **v != 0.0).count();
        all += envs.obs.len();
        envs.step(&[[0.5f32, 0.0]; 16]);
    }
    nz as f64 / all as f64
}

fn main() {
    let steps = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<usize>().ok())
        .unwrap_or(8192)
        .max(2048);
    let root = tempfile::tempdir().expect("tempdir");
    let ctrl = root.path().join("ctrl");
    write_controller(&ctrl);
    let ctrl = ctrl.to_str().expect("utf-8 path").to_string();
    // The table after every run, in one piece: the runs log their arguments on stdout.
    let mut rows = vec![];
    // What Stage II ran before the sparse passes (the dense rows through the default backend,
    // actor then critic), the sparse passes on one thread, and side by side on two (the
    // default where there are two cores).
    let configs: [&[&str]; 3] = [
        &["--first-layer", "dense", "--net-threads", "1"],
        &["--first-layer", "sparse", "--net-threads", "1"],
        &["--first-layer", "sparse", "--net-threads", "2"],
    ];
    for &task in phantom_policy::Task::ALL.iter().filter(|t| t.has_grid()) {
        let name = task.spec().cli_name;
        // Each configuration in turn, twice over: the machine's load drifts; each figure is
        // the better of its two runs.
        let mut best = [0.0f64; 3];
        let mut share = [0.0f64; 3];
        let mut success = [None; 3];
        for k in 0..2 * configs.len() {
            let c = k % configs.len();
            let r = run(root.path(), &ctrl, name, steps, c, configs[c]);
            if r.steps_per_s > best[c] {
                best[c] = r.steps_per_s;
                share[c] = r.update_share;
            }
            success[c] = r.last_success;
        }
        let show = |s: Option<f64>| s.map_or("-".to_string(), |v| format!("{v:.2}"));
        rows.push(format!(
            "| {name} | {:.1} % | {:.0} ({:.0} %) | {:.0} ({:.0} %) | {:.0} ({:.0} %) | {:.2}× | {:.2}× | {} |",
            100.0 * nonzero_share(task),
            best[0],
            100.0 * share[0],
            best[1],
            100.0 * share[1],
            best[2],
            100.0 * share[2],
            best[1] / best[0],
            best[2] / best[0],
            success.map(show).join(", "),
        ));
    }
    println!();
    println!("Stage II whole runs, 16 envs × 128 steps per iteration, {steps} steps per run");
    println!("| task | nonzero inputs | dense, 1 net thread: env-steps/s (update share) | sparse, 1 net thread | sparse, 2 net threads | sparse 1 / dense | sparse 2 / dense | last success |");
    println!("|---|---|---|---|---|---|---|---|");
    for row in rows {
        println!("{row}");
    }
}
