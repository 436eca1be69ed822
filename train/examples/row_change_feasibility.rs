//! Is the row-change task, as spawned, solvable, and is its route observation enough? Drives
//! episodes spawned as the curriculum spawns them (from progress UMIN over 0.3 of the path;
//! UMIN = 0: full maneuvers) with a pure pursuit at speed V (default 0.25 m/s, the experts'
//! turn speed), and prints how they end. The pursuit follows, by default, the nominal path
//! with the privileged pose; with `WP=1`, only the observation's route waypoint (no grid,
//! no pose); with `WP_MODEL=DIR`, a waypoint-task model drives on that waypoint instead.
//! `TRACE=1` prints the first episode step by step. `cargo run --release -p phantom_train
//! --example row_change_feasibility -- [UMIN] [EPISODES] [V]`.
use anyhow::{anyhow, Context as _};
use phantom_core::world::row_change_path;
use phantom_policy::{Policy, Task, Variant};
use phantom_train::eval::probe_config;
use phantom_train::tasks::{training_grid, Env, CONTROL_DT_S, ROW_CHANGE_TIME_LIMIT_S};
use rand::SeedableRng;
use rand_pcg::Pcg64;

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> anyhow::Result<T>
where
    T::Err: std::fmt::Display,
{
    args.get(i).map_or(Ok(default), |s| {
        s.parse()
            .map_err(|e| anyhow!("argument {i} ({s:?}): {e}; usage: [UMIN] [EPISODES] [V]"))
    })
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let umin: f64 = arg(&args, 1, 0.0)?;
    let n: u64 = arg(&args, 2, 100)?;
    let v: f64 = arg(&args, 3, 0.25)?;
    let follow_observation = std::env::var("WP").is_ok();
    let trace = std::env::var("TRACE").is_ok();
    let mut model = match std::env::var("WP_MODEL") {
        Ok(d) => {
            let d = std::path::PathBuf::from(d);
            let p = [Variant::Lpc, Variant::VqLpc]
                .into_iter()
                .find_map(|v| {
                    Policy::load(
                        &d.join("encoder.onnx"),
                        &d.join("decoder.onnx"),
                        &probe_config(Task::WAYPOINT, v, false),
                    )
                    .ok()
                })
                .with_context(|| format!("no non-conditioned waypoint model in {}", d.display()))?;
            Some(p)
        }
        Err(_) => None,
    };
    let (mut succ, mut coll, mut timeouts) = (0, 0, 0);
    for seed in 0..n {
        let mut rng = Pcg64::seed_from_u64(100 + seed);
        let mut env = Env::new(Task::ROW_CHANGE, &training_grid(), &mut rng);
        env.spawn = phantom_train::tasks::SpawnWindow {
            along_path: if umin > 0.0 { 1.0 } else { 0.0 },
            progress_min: umin,
            progress_max: (umin + 0.3).min(1.0),
        };
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut rng, &mut obs);
        let field = env.field().context("a grid task has a field")?.clone();
        // The corridor this episode changes from: the path passing closest to the spawn.
        let p0 = env.pose();
        let us: Vec<f64> = (0..=600).map(|i| f64::from(i) / 400.0).collect();
        let path = (0..field.corridors() - 1)
            .map(|k| row_change_path(&field, k))
            .min_by(|a, b| {
                let d = |p: &phantom_core::world::RowChangePath| {
                    us.iter()
                        .filter(|u| **u <= 1.0)
                        .map(|&u| {
                            let q = p.at(u);
                            (q.x_m - p0.x_m).hypot(q.y_m - p0.y_m)
                        })
                        .fold(f64::INFINITY, f64::min)
                };
                d(a).total_cmp(&d(b))
            })
            .context("a field has corridors")?;
        let len = path.length_m();
        // The path, continued straight past the neighbour's mouth towards the goal.
        let at = |u: f64| -> [f64; 2] {
            let q = path.at(u.min(1.0));
            let e = (u - 1.0).max(0.0) * len;
            [q.x_m + e * q.theta_rad.cos(), q.y_m + e * q.theta_rad.sin()]
        };
        for _ in 0..(ROW_CHANGE_TIME_LIMIT_S / CONTROL_DT_S) as u64 + 1 {
            let p = env.pose();
            let nwp = obs.len() - 2;
            let a = if let Some(m) = &mut model {
                let o = m.step(&obs[nwp..], [0.0; 2])?;
                [o.v_m_s, o.omega_rad_s]
            } else {
                let target = if follow_observation {
                    [f64::from(obs[nwp]), f64::from(obs[nwp + 1])]
                } else {
                    let nearest = us
                        .iter()
                        .copied()
                        .min_by(|a, b| {
                            let d = |u: f64| {
                                let q = at(u);
                                (q[0] - p.x_m).hypot(q[1] - p.y_m)
                            };
                            d(*a).total_cmp(&d(*b))
                        })
                        .unwrap_or(0.0);
                    let t = at(nearest + 0.3 / len);
                    let (s, c) = p.theta_rad.sin_cos();
                    let (dx, dy) = (t[0] - p.x_m, t[1] - p.y_m);
                    [c * dx + s * dy, -s * dx + c * dy]
                };
                let l2 = (target[0] * target[0] + target[1] * target[1]).max(1e-6);
                [v as f32, (v * 2.0 * target[1] / l2).clamp(-2.0, 2.0) as f32]
            };
            if trace && seed == 0 {
                println!(
                    "waypoint {:.2} {:.2}  pose {:.2} {:.2} {:.2}  cmd {:.2} {:.2}",
                    obs[nwp],
                    obs[nwp + 1],
                    p.x_m,
                    p.y_m,
                    p.theta_rad,
                    a[0],
                    a[1]
                );
            }
            let r = env.step(a, &mut rng, &mut obs);
            if r.done {
                succ += usize::from(r.success);
                coll += usize::from(r.collided);
                timeouts += usize::from(r.timed_out);
                break;
            }
        }
    }
    println!("from progress {umin}: success {succ}/{n}, collisions {coll}, time-outs {timeouts}");
    Ok(())
}
