//! `phantom eval`: a bundled model run through `phantom_policy::Policy` (the tract runtime the
//! nodes use, from the ONNX files, not the training nets) on held-out episodes of its task.
//!
//! Metrics:
//! - success rate: episodes ending in success (waypoint: 20 s without missing a waypoint;
//!   grid tasks: goal reached) over episodes run;
//! - OOD action rate: the share of commanded (v, ω) outside the expert data's support. With
//!   both axes divided by the action scale, a command is OOD when its distance to its
//!   [`OOD_K`](crate::controller::OOD_K)-th nearest expert action exceeds the 99th percentile
//!   of the same distance among the expert actions themselves (`ood_support.json`; the one
//!   measure, `phantom_policy::action_support`, the field node judges commands by). Why: a
//!   k-NN radius adapts to the data's density (the experts' many cruise commands, few sharp
//!   turns), needs no assumed shape, and the 99th percentile makes ~1 % of the experts' own
//!   actions the reference level — so "≤ 1 %" reads as "as in-support as the experts".
//! - action histograms of the policy and of the experts (v and ω, 20 bins each).
use std::path::PathBuf;

use clap::Parser;
use phantom_policy::{Policy, PolicyConfig, Task, Variant};
use serde::Serialize;

use crate::controller::Support;
use crate::tasks::{grid_geometry, training_grid, SpawnWindow, TaskSettingsArgs, VecEnv};

/// `phantom eval`: success and OOD rate of a model folder.
#[derive(Debug, Clone, Parser)]
pub struct EvalArgs {
    /// Task.
    #[arg(long, value_parser = Task::value_parser(Task::ALL))]
    pub task: Task,
    /// Model folder (encoder.onnx + decoder.onnx, or policy.onnx).
    #[arg(long)]
    pub model: PathBuf,
    /// Held-out episodes.
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Twin params file to evaluate in (e.g. `phantom sysid --out`'s); default: the default
    /// twin, which the package's `params/twin.yaml` holds.
    #[arg(long)]
    pub twin: Option<PathBuf>,
    /// Seed of the held-out episodes (training uses small seeds).
    #[arg(long, default_value_t = 1_000_003)]
    pub seed: u64,
    /// Parallel environments.
    #[arg(long, default_value_t = 8)]
    pub num_envs: usize,
    /// Task params file, field size, threads.
    #[command(flatten)]
    pub task_settings: TaskSettingsArgs,
    /// Row change: share of episodes spawned along the nominal maneuver, as in training
    /// (default 0: every episode is the full maneuver).
    #[arg(long, default_value_t = 0.0)]
    pub spawn_along_path: f64,
    /// Print only the JSON summary.
    #[arg(long, default_value_t = false)]
    pub json: bool,
    /// Write action histograms (policy vs experts) to this JSON file.
    #[arg(long)]
    pub histograms: Option<PathBuf>,
}

/// Evaluation result.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Successful episodes / episodes.
    pub success_rate: f64,
    /// OOD commands / commands (NaN without a support file).
    pub ood_rate: f64,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes ended by a collision / episodes.
    pub collision_rate: f64,
    /// Episodes ended by the time limit (or a missed waypoint) / episodes.
    pub timeout_rate: f64,
}

fn histogram(xs: impl Iterator<Item = f32>, lo: f32, hi: f32) -> Vec<f64> {
    let mut h = [0.0f64; 20];
    let mut n = 0.0;
    for x in xs {
        let b = (((x - lo) / (hi - lo)) * 20.0).floor().clamp(0.0, 19.0) as usize;
        h[b] += 1.0;
        n += 1.0;
    }
    h.iter().map(|v| v / f64::max(n, 1.0)).collect()
}

/// The policy in `model`: a direct `policy.onnx`, or the encoder and decoder with the variant
/// and conditioning the encoder's contract states (each combination tried in turn, so a
/// model of another task is refused naming the field that differs). With whether it is
/// direct and whether its decoder is conditioned.
fn load_policy(model: &std::path::Path, task: Task) -> anyhow::Result<(Policy, bool, bool)> {
    let direct = model.join("policy.onnx").exists();
    // The contract the node would ask for, read from the encoder file's own claims.
    let (variant, conditioned) = if direct {
        (Variant::Direct, false)
    } else {
        let d = phantom_policy::Policy::load(
            &model.join("encoder.onnx"),
            &model.join("decoder.onnx"),
            &probe_config(task, Variant::Lpc, false),
        );
        match d {
            Ok(p) => (p.variant(), p.conditioned()),
            Err(_) => {
                // Try the other combinations: the error names the differing field.
                let mut found = None;
                for (v, c) in [
                    (Variant::VqLpc, false),
                    (Variant::Lpc, true),
                    (Variant::VqLpc, true),
                ] {
                    if Policy::load(
                        &model.join("encoder.onnx"),
                        &model.join("decoder.onnx"),
                        &probe_config(task, v, c),
                    )
                    .is_ok()
                    {
                        found = Some((v, c));
                        break;
                    }
                }
                found.ok_or_else(|| {
                    anyhow::anyhow!("{} does not hold a {task:?} model", model.display())
                })?
            }
        }
    };
    let cfg = probe_config(task, variant, conditioned);
    let policy = if direct {
        Policy::load_single(&model.join("policy.onnx"), &cfg)?
    } else {
        Policy::load(
            &model.join("encoder.onnx"),
            &model.join("decoder.onnx"),
            &cfg,
        )?
    };
    Ok((policy, direct, conditioned))
}

/// The policy's and the experts' command histograms (`--histograms`), 20 bins over the
/// action range.
fn write_histograms(
    path: &std::path::Path,
    support: Option<&Support>,
    commanded: &[[f32; 2]],
) -> anyhow::Result<()> {
    let (vmax, wmax) = support.map_or((1.2, 3.0), |s| (s.action_scale[0], s.action_scale[1]));
    let ex = support
        .map(|s| s.expert_actions.clone())
        .unwrap_or_default();
    let h = serde_json::json!({
        "v_range_m_s": [-vmax, vmax], "omega_range_rad_s": [-wmax, wmax], "bins": 20,
        "policy_v": histogram(commanded.iter().map(|a| a[0]), -vmax, vmax),
        "expert_v": histogram(ex.iter().map(|a| a[0]), -vmax, vmax),
        "policy_omega": histogram(commanded.iter().map(|a| a[1]), -wmax, wmax),
        "expert_omega": histogram(ex.iter().map(|a| a[1]), -wmax, wmax),
    });
    std::fs::write(path, serde_json::to_string_pretty(&h)?)?;
    Ok(())
}

/// Runs the evaluation.
pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    if !args.json {
        println!("eval args: {args:?}");
    }
    let task = args.task;
    // A model without a support file has no OOD rate; a corrupt one is an error, not a
    // silently missing figure.
    let support: Option<Support> = Support::load(&args.model)?;
    let (mut policy, direct, conditioned) = load_policy(&args.model, task)?;
    let twin = crate::twin_file::load_or_default(args.twin.as_deref())?;
    let task_settings = args.task_settings.settings()?;
    task_settings.validate()?;
    let mut envs = VecEnv::new(task, args.num_envs, args.seed, |e| {
        e.set_settings(&task_settings);
        e.spawn = SpawnWindow {
            along_path: args.spawn_along_path,
            ..SpawnWindow::default()
        };
        e.set_conditioned(conditioned);
        e.set_twin_params(&twin);
    })
    .with_threads(args.task_settings.threads());
    let d = envs.obs_dim;
    let (mut eps, mut succ, mut ood, mut cmds) = (0usize, 0usize, 0usize, 0usize);
    let (mut collisions, mut timeouts) = (0usize, 0usize);
    let mut commanded: Vec<[f32; 2]> = Vec::new();
    // Count only the first `episodes` episodes started (each env's episodes in order).
    let per_env = args.episodes.div_ceil(args.num_envs);
    let mut done_per_env = vec![0usize; args.num_envs];
    while done_per_env.iter().any(|n| *n < per_env) {
        let mut actions = vec![[0.0f32; 2]; args.num_envs];
        for i in 0..args.num_envs {
            // The env's observation is the nodes' (`CommandPath`): with the last command
            // already in it when the decoder is conditioned.
            let obs = &envs.obs[i * d..(i + 1) * d];
            let out = policy.step(obs, envs.envs[i].last_action())?;
            let mut a = [out.v_m_s, out.omega_rad_s];
            if direct {
                // The node's safety limits clamp a direct policy to its action range.
                let s = policy.action_scale();
                a = [a[0].clamp(-s[0], s[0]), a[1].clamp(-s[1], s[1])];
            }
            actions[i] = a;
            if done_per_env[i] < per_env {
                cmds += 1;
                commanded.push(a);
                if let Some(s) = &support {
                    if s.is_ood(a) {
                        ood += 1;
                    }
                }
            }
        }
        let outs = envs.step(&actions);
        for i in 0..args.num_envs {
            if outs[i].done && done_per_env[i] < per_env {
                done_per_env[i] += 1;
                eps += 1;
                succ += usize::from(outs[i].success);
                collisions += usize::from(outs[i].collided);
                timeouts += usize::from(outs[i].timed_out);
            }
        }
    }
    let report = EvalReport {
        success_rate: succ as f64 / eps.max(1) as f64,
        ood_rate: if support.is_some() {
            ood as f64 / cmds.max(1) as f64
        } else {
            f64::NAN
        },
        episodes: eps,
        collision_rate: collisions as f64 / eps.max(1) as f64,
        timeout_rate: timeouts as f64 / eps.max(1) as f64,
    };
    if let Some(path) = &args.histograms {
        write_histograms(path, support.as_ref(), &commanded)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "success_rate": report.success_rate, "ood_rate": report.ood_rate,
                "episodes": report.episodes, "collision_rate": report.collision_rate,
                "timeout_rate": report.timeout_rate,
            })
        );
    } else {
        println!("eval: {report:?}");
    }
    Ok(report)
}

/// The PolicyConfig a node with these settings would build for `task`.
pub fn probe_config(task: Task, variant: Variant, conditioned: bool) -> PolicyConfig {
    let grid = task.has_grid().then(|| grid_geometry(&training_grid()));
    let (obs_dim, obs_layout, obs_units, grid) =
        crate::export::obs_contract(task, conditioned, grid);
    PolicyConfig {
        task,
        variant,
        conditioned,
        obs_dim,
        obs_layout,
        obs_units,
        grid_frame: grid.map(|_| crate::tasks::grid_frame(&training_grid())),
        grid,
        control_rate_hz: None,
        action_scale: None,
    }
}
