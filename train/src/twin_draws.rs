//! `phantom train twins`: robots drawn from a task params file's domain randomization, one
//! twin params file each, for the tools that take one robot at a time.
//!
//! Why: Stage I's decoder can only emit what its demonstrations hold. Demonstrations recorded on
//! the default twin alone (yaw gain 0.7) hold |ω| ≤ 1.2 rad/s in 99 % of samples, so a policy over
//! that decoder cannot turn a robot with yaw gain 0.3 as tightly as its waypoints need. `phantom
//! sim --twin-params` with these files drives the experts over the same robots Stage II trains
//! on, each episode on its own robot, and with `--model-from-twin` each expert predicts with the
//! robot it drives (a privileged expert: it knows the draw, the policy must infer it from its
//! past commands and the measured velocities).
//!
//! The draw is Stage II's ([`RandomizedTwin`]: the randomization's robot dynamics, wheel slip,
//! a constant world force and the side slope) on the base twin of `--twin`; the per-period
//! yaw-rate impulses are no robot parameter and are not written.
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use phantom_core::twin::TwinParams;

use crate::tasks::{env_stream, RandomizedTwin, TaskSettings};

/// Arguments of `phantom train twins`.
#[derive(Debug, Clone, Parser)]
pub struct TwinsArgs {
    /// Task params file whose `randomization` the robots are drawn from (e.g.
    /// `train/params/stage2_task_wide.yaml`); default: `train/params/stage2_task.yaml`'s.
    #[arg(long)]
    pub task_params: Option<PathBuf>,
    /// Base twin params file the draws start from (e.g. `phantom sysid --out`'s); default: the
    /// default twin.
    #[arg(long)]
    pub twin: Option<PathBuf>,
    /// Robots to draw.
    #[arg(long, default_value_t = 12)]
    pub count: usize,
    /// Seed: robot `i` is drawn from the stream of (seed, i), so a count's robots are a larger
    /// count's first ones.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: `twin_000.yaml`, `twin_001.yaml`, … (ROS 2 layout, `twin:`).
    #[arg(long)]
    pub out: PathBuf,
}

/// The `count` robots of `args`, in order.
pub fn draw(args: &TwinsArgs) -> anyhow::Result<Vec<TwinParams>> {
    if args.count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let settings = TaskSettings::load_or_default(args.task_params.as_deref())?;
    settings.validate()?;
    let base = crate::twin_file::load_or_default(args.twin.as_deref())?;
    Ok((0..args.count)
        .map(|i| {
            let mut rng = env_stream(args.seed, i);
            RandomizedTwin::new(base.clone(), &settings.randomization, &mut rng)
                .drawn_params()
                .clone()
        })
        .collect())
}

/// A twin params file's text: `twin: ros__parameters:` over `params`, after a comment line.
pub fn params_file_text(params: &TwinParams, comment: &str) -> anyhow::Result<String> {
    let doc = serde_json::json!({ "twin": { "ros__parameters": params } });
    Ok(format!("# {comment}\n{}", serde_norway::to_string(&doc)?))
}

/// One robot's figures as a table row: yaw gain, speed efficiency, lags, delay, ω per v, bias,
/// world force.
fn summary(p: &TwinParams) -> String {
    let f = &p.external_force;
    format!(
        "| {:.2} | {:.2} | {:.3} / {:.3} | {:.3} | {:+.3} | {:+.3} | {:+.1}, {:+.1} |",
        p.omega_gain.gain * p.wheel_slip.omega_efficiency,
        p.wheel_slip.v_efficiency,
        p.first_order_lag.tau_v_s,
        p.first_order_lag.tau_omega_s,
        p.transport_delay.delay_s,
        p.lr_asymmetry.omega_per_v_rad_m,
        p.yaw_bias.bias_rad_s,
        f.force_x_n,
        f.force_y_n,
    )
}

/// Runs `phantom train twins`: writes the files, prints one row per robot; returns the paths.
pub fn run(args: &TwinsArgs) -> anyhow::Result<Vec<PathBuf>> {
    let robots = draw(args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    println!("| file | yaw gain × ω efficiency | v efficiency | τ_v / τ_ω s | delay s | ω per v rad/m | yaw bias rad/s | world force x, y N |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut paths = Vec::with_capacity(robots.len());
    for (i, p) in robots.iter().enumerate() {
        let path = args.out.join(format!("twin_{i:03}.yaml"));
        let comment = format!(
            "robot {i} of `phantom train twins --seed {} --count {}` ({})",
            args.seed,
            args.count,
            args.task_params
                .as_deref()
                .map_or("the default task params".into(), |t| t
                    .display()
                    .to_string())
        );
        std::fs::write(&path, params_file_text(p, &comment)?)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("| {} |{}", path.display(), &summary(p)[1..]);
        paths.push(path);
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(out: &std::path::Path, task_params: Option<PathBuf>) -> TwinsArgs {
        TwinsArgs {
            task_params,
            twin: None,
            count: 6,
            seed: 3,
            out: out.to_path_buf(),
        }
    }

    /// What is written is what was drawn, read back as a twin params file the tools load, and
    /// the wide randomization's robots span its yaw-gain range.
    #[test]
    fn written_robots_read_back_as_drawn_and_span_the_wide_range() {
        let dir = tempfile::tempdir().expect("tempdir");
        let wide = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("params/stage2_task_wide.yaml");
        let a = args(dir.path(), Some(wide));
        let paths = run(&a).expect("twins");
        let drawn = draw(&a).expect("draw");
        assert_eq!(paths.len(), 6);
        let mut gains = Vec::new();
        for (path, p) in paths.iter().zip(&drawn) {
            let text = std::fs::read_to_string(path).expect("read");
            let back = TwinParams::from_params_file(&text).expect("a twin params file");
            assert_eq!(&back, p, "{}", path.display());
            gains.push(p.omega_gain.gain);
        }
        let (lo, hi) = gains
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), g| (l.min(*g), h.max(*g)));
        assert!(lo >= 0.2 && hi <= 1.0, "yaw gains {gains:?}");
        assert!(
            hi - lo > 0.3,
            "six wide draws span more than 0.3: {gains:?}"
        );
        // The default randomization leaves the robot's yaw gain the default twin's.
        let narrow = draw(&args(dir.path(), None)).expect("draw");
        assert!(narrow
            .iter()
            .all(|p| p.omega_gain.gain == TwinParams::default().omega_gain.gain));
    }

    #[test]
    fn no_robots_is_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let e = draw(&TwinsArgs {
            count: 0,
            ..args(dir.path(), None)
        })
        .expect_err("count 0");
        assert!(e.to_string().contains("--count"), "{e}");
    }
}
