//! Where row-change episodes end: drives a model folder through full maneuvers and prints,
//! per episode, the outcome, its duration and the final pose in the field frame (x along the
//! rows from their start, y across from row 0, heading), so a failing policy's failure mode
//! can be read off. `cargo run --release -p phantom_train --example row_change_outcomes --
//! MODEL_DIR [EPISODES]`.
use phantom_policy::Task;
use phantom_policy::{Policy, Variant};
use phantom_train::eval::probe_config;
use phantom_train::tasks::VecEnv;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(
        args.get(1)
            .ok_or_else(|| anyhow::anyhow!("usage: row_change_outcomes MODEL_DIR [EPISODES]"))?,
    );
    let episodes: usize = args.get(2).map_or(Ok(40), |s| s.parse())?;
    let mut policy = None;
    for (v, c) in [
        (Variant::Lpc, false),
        (Variant::VqLpc, false),
        (Variant::Lpc, true),
        (Variant::VqLpc, true),
    ] {
        if let Ok(p) = Policy::load(
            &dir.join("encoder.onnx"),
            &dir.join("decoder.onnx"),
            &probe_config(Task::ROW_CHANGE, v, c),
        ) {
            policy = Some((p, c));
            break;
        }
    }
    let (mut policy, conditioned) = policy.ok_or_else(|| anyhow::anyhow!("no row-change model"))?;
    // Optional spawn settings from the environment: a malformed value is an error, not 0.
    let env_f64 = |name: &str| -> anyhow::Result<f64> {
        std::env::var(name).map_or(Ok(0.0), |s| {
            s.parse().map_err(|e| anyhow::anyhow!("{name}={s:?}: {e}"))
        })
    };
    let (along, progress_min) = (env_f64("ALONG")?, env_f64("UMIN")?);
    let mut envs = VecEnv::new(Task::ROW_CHANGE, 1, 1_000_003, |e| {
        e.spawn.along_path = along;
        e.spawn.progress_min = progress_min;
    });
    let d = envs.obs_dim;
    let mut last = [0.0f32; 2];
    let mut steps = 0;
    let mut acts: Vec<[f32; 2]> = Vec::new();
    for _ in 0..episodes {
        loop {
            let mut obs = envs.obs[..d].to_vec();
            if conditioned {
                obs.extend(last);
            }
            let out = policy.step(&obs, last)?;
            let a = [out.v_m_s, out.omega_rad_s];
            let env = &envs.envs[0];
            let f = env.field().expect("grid task").settings().clone();
            let p = env.pose();
            let (s, c) = f.pose.theta_rad.sin_cos();
            let (dx, dy) = (p.x_m - f.pose.x_m, p.y_m - f.pose.y_m);
            let (fx, fy) = (c * dx + s * dy, -s * dx + c * dy);
            let th = (p.theta_rad - f.pose.theta_rad)
                .sin()
                .atan2((p.theta_rad - f.pose.theta_rad).cos());
            acts.push(a);
            let o = envs.step(&[a])[0];
            steps += 1;
            last = if o.done { [0.0; 2] } else { a };
            if o.done {
                let what = if o.success {
                    "goal"
                } else if o.collided {
                    "collision"
                } else {
                    "time-out"
                };
                let mean_v = acts.iter().map(|a| a[0]).sum::<f32>() / acts.len() as f32;
                let mean_w = acts.iter().map(|a| a[1]).sum::<f32>() / acts.len() as f32;
                println!(
                    "{what:9} t {:5.1} s  x {:5.2} (row end {:.2})  y {:5.2} (spacing {:.2})  θ {:5.2}  mean v {:.2} ω {:.2}",
                    steps as f64 * 0.1, fx, f.row_length_m, fy, f.row_spacing_m, th, mean_v, mean_w
                );
                steps = 0;
                acts.clear();
                break;
            }
        }
    }
    Ok(())
}
