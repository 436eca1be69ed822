//! Stage II throughput on the grid tasks, the environments stepped on one thread and on every
//! core, in one run: rollout env-steps/s (policy
//! and value passes plus the environments' steps, the PPO update excluded: what the
//! simulator's threading can change) and the ratio; and whole-run env-steps/s (with the
//! update). The two runs of a task must log the same `metrics.jsonl`: the threads
//! do not change the rollouts.
//!
//! The controller is a Stage I one of the bundled size (4-d latent, decoder `[4, 128, 128, 2]`)
//! with random weights: the time does not depend on what the decoder learned.
//!
//! `cargo bench -p phantom_train --bench stage2_env_steps [-- STEPS [THREADS]]` (default 8192
//! steps per run; threads: the machine's cores)
use std::time::Instant;

mod common;

use common::{stage2_args, write_controller};
use phantom_train::ppo;

/// One run's lines of `file` (`metrics.jsonl` or `timings.jsonl`).
fn lines_of(out: &std::path::Path, file: &str) -> Vec<serde_json::Map<String, serde_json::Value>> {
    std::fs::read_to_string(out.join(file))
        .expect("metrics")
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .expect("json")
                .as_object()
                .expect("object")
                .clone()
        })
        .collect()
}

struct Run {
    rollout_steps_per_s: f64,
    whole_steps_per_s: f64,
    env_share: f64,
    lines: Vec<serde_json::Map<String, serde_json::Value>>,
}

fn run(root: &std::path::Path, ctrl: &str, task: &str, steps: usize, threads: usize) -> Run {
    let out = root.join(format!("{task}-{threads}"));
    let _ = std::fs::remove_dir_all(&out);
    let threads = threads.to_string();
    let extra = [
        "--num-envs",
        "16",
        "--num-steps",
        "128",
        "--threads",
        &threads,
    ];
    let args = stage2_args(task, ctrl, &out, steps, &extra);
    let t = Instant::now();
    ppo::run(&args).expect("stage2");
    let whole = t.elapsed().as_secs_f64();
    let lines = lines_of(&out, "metrics.jsonl");
    let timings = lines_of(&out, "timings.jsonl");
    let mean = |k: &str| {
        timings.iter().map(|l| l[k].as_f64().expect(k)).sum::<f64>() / timings.len() as f64
    };
    // Rollout rate: steps over the rollouts' summed time (each line is one iteration's).
    let per_iteration = 16.0 * 128.0;
    let rollout_s: f64 = timings
        .iter()
        .map(|l| per_iteration / l["rollout_env_steps_per_s"].as_f64().expect("rate"))
        .sum();
    Run {
        rollout_steps_per_s: per_iteration * timings.len() as f64 / rollout_s,
        whole_steps_per_s: (per_iteration * lines.len() as f64) / whole,
        env_share: mean("env_step_share"),
        lines,
    }
}

fn main() {
    let argv: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let steps = argv.first().copied().unwrap_or(8192).max(2048);
    let cores = argv
        .get(1)
        .copied()
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
        .max(1);
    let root = tempfile::tempdir().expect("tempdir");
    let ctrl = root.path().join("ctrl");
    write_controller(&ctrl);
    let ctrl = ctrl.to_str().expect("utf-8 path").to_string();
    // The table after every run, in one piece (the runs log their arguments on stdout), then
    // the ratios (`phantom figures`).
    let (mut rows, mut ratios) = (vec![], vec![]);
    let grid_tasks = phantom_policy::Task::ALL.iter().filter(|t| t.has_grid());
    for task in grid_tasks.map(|t| t.spec().cli_name) {
        // 1, N, 1, N: the machine's load drifts; each figure is the better of its two runs.
        let mut best: [Option<Run>; 2] = [None, None];
        for k in 0..4 {
            let threads = if k % 2 == 0 { 1 } else { cores };
            let r = run(root.path(), &ctrl, task, steps, threads);
            let slot = &mut best[k % 2];
            if slot
                .as_ref()
                .is_none_or(|b| r.rollout_steps_per_s > b.rollout_steps_per_s)
            {
                *slot = Some(r);
            }
        }
        let [Some(one), Some(many)] = best else {
            unreachable!("both slots are filled")
        };
        assert_eq!(
            one.lines, many.lines,
            "{task}: the threads changed the rollouts"
        );
        for (threads, r) in [(1, &one), (cores, &many)] {
            rows.push(format!(
                "| {task} | {threads} | {:.0} | {:.2} | {:.0} |",
                r.rollout_steps_per_s, r.env_share, r.whole_steps_per_s
            ));
        }
        ratios.push(format!(
            "{task}: rollout {:.2}× , whole run {:.2}× with {cores} threads (same rollouts, bit for bit)",
            many.rollout_steps_per_s / one.rollout_steps_per_s,
            many.whole_steps_per_s / one.whole_steps_per_s
        ));
    }
    println!();
    println!(
        "Stage II env-steps/s, 16 envs × 128 steps per iteration, {steps} steps per run, 1 thread vs {cores}"
    );
    println!(
        "| task | threads | rollout env-steps/s | environments' share of the rollout | whole run env-steps/s |"
    );
    println!("|---|---|---|---|---|");
    for row in rows {
        println!("{row}");
    }
    println!();
    for r in ratios {
        println!("{r}");
    }
}
