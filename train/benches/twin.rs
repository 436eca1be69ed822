//! Env-steps/s of 1024 parallel twins on this machine's cores, without and with the LiDAR
//! emulation (3 channels × 180 beams), against a floor measured in the same run: one
//! explicit-Euler unicycle step over the same arrays and threads (memory traffic and thread
//! hand-off, no model). Run: `cargo bench -p phantom_train --bench twin`.
use std::time::{Duration, Instant};

use phantom_core::grid::GridSettings;
use phantom_core::twin::{TwinInput, TwinParams};
use phantom_core::world::{FieldSettings, LidarSettings};
use phantom_train::{DomainRandomization, VecSim, VecSimSettings};

const ENVS: usize = 1024;

fn sim(threads: usize, lidar: bool, grid: bool) -> VecSim {
    let settings = VecSimSettings {
        envs: ENVS,
        threads,
        lidar,
        grid,
        ..VecSimSettings::default()
    };
    match VecSim::new(
        settings,
        &TwinParams::default(),
        &DomainRandomization::default(),
        &FieldSettings::default(),
        &LidarSettings::default(),
        &GridSettings::default(),
    ) {
        Ok(s) => s,
        Err(e) => panic!("benchmark settings: {e}"),
    }
}

/// Env-steps/s over at least `budget` (after a warm-up), best of 3 runs.
fn measure(s: &mut VecSim, floor: bool, budget: Duration) -> f64 {
    let cmds: Vec<TwinInput> = (0..ENVS)
        .map(|i| TwinInput::new(0.6, 0.2 * ((i % 7) as f64 - 3.0)))
        .collect();
    let one = |s: &mut VecSim| {
        let r = if floor {
            s.step_unicycle_floor(&cmds)
        } else {
            s.step(&cmds)
        };
        if let Err(e) = r {
            panic!("step: {e}");
        }
    };
    for _ in 0..5 {
        one(s);
    }
    let mut best = 0.0f64;
    for _ in 0..3 {
        let t0 = Instant::now();
        let mut calls = 0u64;
        while t0.elapsed() < budget {
            one(s);
            calls += 1;
        }
        best = best.max((calls * ENVS as u64) as f64 / t0.elapsed().as_secs_f64());
    }
    best
}

fn main() {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let budget = Duration::from_millis(700);
    println!("{ENVS} environments, {threads} threads, dt 0.02 s, default effect chain + DR slip/force/impulses");
    let floor = measure(&mut sim(threads, false, false), true, budget);
    println!(
        "{:<44} {:>12.3e} env-steps/s",
        "floor: unicycle Euler, same arrays/threads", floor
    );
    let goals = [
        ("twin (RK4, effects, DR, collision)", false, false, 1e6),
        ("twin + LiDAR 3×180 (scan only)", true, false, 1e5),
        ("twin + LiDAR 3×180 + GridBuilder", true, true, 1e5),
    ];
    for (name, lidar, grid, goal) in goals {
        let r = measure(&mut sim(threads, lidar, grid), false, budget);
        println!(
            "{name:<44} {r:>12.3e} env-steps/s   {:>6.1}× slower than floor   goal {goal:.0e}: {}",
            floor / r,
            if r >= goal { "met" } else { "NOT met" }
        );
    }
    let one = measure(&mut sim(1, true, true), false, budget);
    println!(
        "{:<44} {one:>12.3e} env-steps/s   (thread scaling reference)",
        "twin + LiDAR + grid, 1 thread"
    );
}
