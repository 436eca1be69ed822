//! Env-steps/s of the robot both training stages drive (`tasks::RandomizedTwin`: the
//! randomized twin with its footprint checked against the field and its yaw-rate impulses),
//! 1024 of them on this machine's cores, without and with the LiDAR emulation (3 channels ×
//! 180 beams) and the grid, and of Stage II's whole environment step (`tasks::VecEnv`, the
//! under-canopy task: the nodes' command path, observation and rules on top), against a floor
//! measured in the same run: explicit-Euler unicycle substeps over the same robots and threads
//! (memory traffic and thread hand-off, no model).
//!
//! One env-step is one control period (0.1 s: five 0.02 s twin substeps, one scan, one grid),
//! what `tasks::Env::step` and a Stage I 10 Hz frame advance. The robots drive 0.6 m/s at
//! seven yaw rates in eight randomized under-canopy fields and start again at their corridor's
//! entry after a collision or 5 s. Run: `cargo bench -p phantom_train --bench twin`.
use std::time::{Duration, Instant};

use phantom_core::grid::{GridBuilder, Levelling};
use phantom_core::twin::{TwinInput, TwinParams, TwinState};
use phantom_core::world::{Field, LidarEmulator, LidarSettings, Pose2};
use phantom_policy::Task;
use phantom_train::tasks::{
    env_stream, random_field, training_grid, RandomizedTwin, TaskSettings, VecEnv, CONTROL_DT_S,
    TWIN_DT_S,
};
use rand_pcg::Pcg64;

const ENVS: usize = 1024;
const FIELDS: usize = 8;
/// Control periods before a robot starts again (5 s).
const EPISODE: u32 = 50;

/// What one robot of the component measurements carries.
struct Robot {
    twin: RandomizedTwin,
    rng: Pcg64,
    field: usize,
    start: Pose2,
    periods: u32,
    cmd: TwinInput,
    lidar: LidarEmulator,
    grid: GridBuilder,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
}

/// How much of the world a component measurement steps.
#[derive(Clone, Copy, PartialEq)]
enum Layer {
    Floor,
    Twin,
    Lidar,
    Grid,
}

fn robots(settings: &TaskSettings) -> (Vec<Field>, Vec<Robot>) {
    let mut rng = env_stream(0, ENVS);
    let fields: Vec<(Field, u32)> = (0..FIELDS)
        .map(|_| random_field(settings, &mut rng))
        .collect();
    let dr = &settings.randomization;
    let lidar = LidarSettings {
        range_noise_std_m: dr.lidar_noise_std_m,
        dropout_probability: dr.lidar_dropout,
        ..LidarSettings::default()
    };
    let robots = (0..ENVS)
        .map(|i| {
            let mut rng = env_stream(0, i);
            let (field, corridor) = &fields[i % FIELDS];
            let start = field.corridor_entry(*corridor, 0.5);
            let mut twin = RandomizedTwin::new(TwinParams::default(), dr, &mut rng);
            twin.set_state(at_rest(start));
            Robot {
                twin,
                rng,
                field: i % FIELDS,
                start,
                periods: 0,
                cmd: TwinInput::new(0.6, 0.2 * ((i % 7) as f64 - 3.0)),
                lidar: LidarEmulator::new(lidar.clone()).expect("lidar settings"),
                grid: GridBuilder::new(training_grid()).expect("grid settings"),
                ranges: Vec::new(),
                points: Vec::new(),
            }
        })
        .collect();
    (fields.into_iter().map(|(f, _)| f).collect(), robots)
}

fn at_rest(p: Pose2) -> TwinState {
    TwinState {
        x_m: p.x_m,
        y_m: p.y_m,
        theta_rad: p.theta_rad,
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    }
}

/// One control period of one robot, as far as `layer` goes.
fn period(r: &mut Robot, fields: &[Field], layer: Layer) {
    let field = &fields[r.field];
    if layer == Layer::Floor {
        let mut s = *r.twin.state();
        for _ in 0..(CONTROL_DT_S / TWIN_DT_S).round() as usize {
            let (sin, cos) = s.theta_rad.sin_cos();
            s.x_m += r.cmd.v_m_s * cos * TWIN_DT_S;
            s.y_m += r.cmd.v_m_s * sin * TWIN_DT_S;
            s.theta_rad += r.cmd.omega_rad_s * TWIN_DT_S;
            (s.v_m_s, s.omega_rad_s) = (r.cmd.v_m_s, r.cmd.omega_rad_s);
        }
        r.twin.set_state(s);
        return;
    }
    let collided = r.twin.control_period(r.cmd, Some(field), &mut r.rng);
    if layer != Layer::Twin {
        r.lidar.scan(
            field.index(),
            &r.twin.pose(),
            &mut r.rng,
            &mut r.ranges,
            &mut r.points,
        );
        if layer == Layer::Grid {
            r.grid.build_from_points(
                r.points.iter().copied(),
                &Levelling::NONE,
                u64::from(r.periods) * 100_000_000,
            );
        }
    }
    r.periods += 1;
    if collided || r.periods == EPISODE {
        r.twin.set_state(at_rest(r.start));
        r.periods = 0;
    }
}

/// Runs `f` on every item over `threads` scoped threads (the caller's is one of them).
fn par<T: Send>(items: &mut [T], threads: usize, f: &(impl Fn(&mut T) + Sync)) {
    let per = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let mut chunks = items.chunks_mut(per);
        let first = chunks.next();
        for c in chunks {
            s.spawn(move || c.iter_mut().for_each(f));
        }
        first.into_iter().flatten().for_each(f);
    });
}

/// Env-steps/s of `one` (`steps` env-steps a call) over at least `budget` after a warm-up,
/// best of 3 runs.
fn measure(steps: usize, budget: Duration, mut one: impl FnMut()) -> f64 {
    for _ in 0..5 {
        one();
    }
    let mut best = 0.0f64;
    for _ in 0..3 {
        let t0 = Instant::now();
        let mut calls = 0u64;
        while t0.elapsed() < budget {
            one();
            calls += 1;
        }
        best = best.max((calls * steps as u64) as f64 / t0.elapsed().as_secs_f64());
    }
    best
}

fn components(settings: &TaskSettings, layer: Layer, threads: usize, budget: Duration) -> f64 {
    let (fields, mut robots) = robots(settings);
    measure(ENVS, budget, || {
        par(&mut robots, threads, &|r: &mut Robot| {
            period(r, &fields, layer)
        })
    })
}

fn main() {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    // 50 ms a measurement under `PHANTOM_FIGURE_BUDGET=small` (`phantom figures --check`: the
    // block's shape, not its numbers).
    let small = std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small");
    let budget = Duration::from_millis(if small { 50 } else { 700 });
    let settings = TaskSettings::default();
    // The conditions on stderr: stdout is the README's figure (`phantom figures`).
    eprintln!(
        "{ENVS} robots, {threads} threads, one env-step = one 0.1 s control period (5 twin \
         substeps of 0.02 s), default effect chain + the tasks' default randomization"
    );
    let floor = components(&settings, Layer::Floor, threads, budget);
    println!(
        "{:<48} {:>12.3e} env-steps/s",
        "floor: unicycle Euler, same robots/threads", floor
    );
    let report = |name: &str, r: f64, goal: Option<f64>| {
        let goal = goal.map_or(String::new(), |g| {
            format!(
                "   goal {g:.0e}: {}",
                if r >= g { "met" } else { "NOT met" }
            )
        });
        println!(
            "{name:<48} {r:>12.3e} env-steps/s   {:>6.1}× slower than floor{goal}",
            floor / r
        );
    };
    for (name, layer, goal) in [
        ("twin (RK4, effects, DR, collision)", Layer::Twin, 1e6),
        ("twin + LiDAR 3×180 (scan only)", Layer::Lidar, 1e5),
        ("twin + LiDAR 3×180 + GridBuilder", Layer::Grid, 1e5),
    ] {
        let r = components(&settings, layer, threads, budget);
        report(name, r, Some(goal));
        if layer == Layer::Twin {
            let substeps = (CONTROL_DT_S / TWIN_DT_S).round();
            println!(
                "{:<48} {:>12.3e} twin substeps/s",
                "  the same in 0.02 s twin steps",
                r * substeps
            );
        }
    }
    let one = components(&settings, Layer::Grid, 1, budget);
    println!(
        "{:<48} {one:>12.3e} env-steps/s   (thread scaling reference)",
        "twin + LiDAR + grid, 1 thread"
    );
    // Stage II's step: the above plus the command path, the observation and the task's rules
    // (and its episodes' resets, each a new field).
    let mut env = VecEnv::new(Task::UNDER_CANOPY, ENVS, 0, |_| {}).with_threads(threads);
    let actions: Vec<[f32; 2]> = (0..ENVS)
        .map(|i| [0.6, 0.2 * ((i % 7) as f32 - 3.0)])
        .collect();
    let whole = measure(ENVS, budget, || {
        env.step(&actions);
    });
    report("tasks::VecEnv::step, under-canopy", whole, None);
}
