//! Can a frozen Stage I decoder drive the row change at all? Runs the full maneuver with the
//! row-change expert (privileged state) and, at every step, replaces its command by the
//! nearest one the decoder can produce: the nearest decoded codeword (VQ-LPC), or the nearest
//! of N decoded prior draws z ~ N(0, σ²I) (LPC), in the OOD metric's scaled axes. Prints the
//! success rate of the expert itself and of its projection. `cargo run --release -p
//! phantom_train --example row_change_oracle -- STAGE1_DIR [EPISODES] [SIGMA]`.
use phantom_core::expert::RobotState;
use phantom_policy::Task;
use phantom_train::controller::{Controller, Variant};
use phantom_train::tasks::{
    row_change_expert, training_grid, Env, CONTROL_DT_S, ROW_CHANGE_TIME_LIMIT_S,
};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = args
        .get(1)
        .ok_or_else(|| anyhow::anyhow!("usage: row_change_oracle STAGE1_DIR [EPISODES] [SIGMA]"))?;
    let c = Controller::load(&std::path::Path::new(dir).join("controller.json"))?;
    let n: u64 = args.get(2).map_or(Ok(100), |s| s.parse())?;
    let sigma: f32 = args.get(3).map_or(Ok(1.0), |s| s.parse())?;
    let mut rng = Pcg64::seed_from_u64(7);
    // The decoder's action set (physical units).
    let set: Vec<[f32; 2]> = if c.variant == Variant::VqLpc {
        (0..c.codebook_size())
            .map(|k| c.decode_code(k, [0.0; 2]))
            .collect::<Vec<_>>()
    } else {
        (0..4000)
            .map(|_| {
                let z: Vec<f32> = (0..c.latent_dim)
                    .map(|_| {
                        let e: f32 = StandardNormal.sample(&mut rng);
                        sigma * e
                    })
                    .collect();
                c.decode(&z, [0.0; 2])
            })
            .collect::<Vec<_>>()
    }
    .into_iter()
    .map(|r| [r[0] * c.action_scale[0], r[1] * c.action_scale[1]])
    .collect();
    let project = |a: [f32; 2]| -> [f32; 2] {
        *set.iter()
            .min_by(|p, q| {
                let d = |x: &[f32; 2]| {
                    ((x[0] - a[0]) / c.action_scale[0]).hypot((x[1] - a[1]) / c.action_scale[1])
                };
                d(p).total_cmp(&d(q))
            })
            .expect("non-empty action set")
    };
    for projected in [false, true] {
        let (mut succ, mut coll) = (0, 0);
        for seed in 0..n {
            let mut rng = Pcg64::seed_from_u64(100 + seed);
            let mut env = Env::new(Task::ROW_CHANGE, &training_grid(), &mut rng);
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset(&mut rng, &mut obs);
            let mut expert = row_change_expert(env.field().expect("grid task"))?;
            for i in 0..(ROW_CHANGE_TIME_LIMIT_S / CONTROL_DT_S) as u64 + 1 {
                let out = expert.step(&RobotState::from(env.twin_state()), i * 100_000_000);
                let mut a = [out.v_m_s as f32, out.omega_rad_s as f32];
                if projected {
                    a = project(a);
                }
                let r = env.step(a, &mut rng, &mut obs);
                if r.done {
                    succ += usize::from(r.success);
                    coll += usize::from(r.collided);
                    break;
                }
            }
        }
        println!(
            "{}: success {}/{n}, collisions {coll}",
            if projected {
                "expert projected onto the decoder"
            } else {
                "expert"
            },
            succ
        );
    }
    Ok(())
}
