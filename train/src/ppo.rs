//! Stage II: PPO (thesis §2.3, eq. (3)) with the frozen Stage I decoder as the action space,
//! and the direct baseline without it. CleanRL's `ppo_continuous_action.py` / `ppo.py`, read
//! top to bottom:
//!
//! - action space: LPC → diagonal Gaussian over the latent z (state-independent log-std), the
//!   action is decoder(z [, a_prev]) ⊙ scale; VQ-LPC → categorical over the K frozen codewords;
//!   direct → diagonal Gaussian over the raw action, clipped to [−1, 1] ⊙ scale;
//! - the LPC head starts at σ = e^−1 ≈ 0.37, not CleanRL's σ = 1: with a zero mean, σ = 1 is
//!   the Stage I prior N(0, I), and the decoder was trained on posterior samples, which fill
//!   only part of it (`stage1_report.json`: `prior_ood_rate` 8 % against `posterior_ood_rate`
//!   1.3 %, the posterior's σ well below 1 on the used dimensions). Exploring at the prior's
//!   scale, PPO finds the decoder's extrapolated actions (driving faster than any expert pays
//!   on the waypoint reward) and the mean follows: 41.8 % OOD at σ₀ = 1, 0 % at σ₀ = 0.37
//!   (`docs/experiments.md`);
//! - the encoder (actor) sees the task observation, + the last action (m/s, rad/s) for
//!   conditioned decoders; observations normalised by running mean/variance (frozen within an
//!   iteration), baked into the exported encoder's first layer;
//! - GAE(γ, λ), advantage normalisation per minibatch, clipped surrogate, clipped value loss,
//!   entropy bonus, global gradient clipping, Adam (ε = 1e-5) with linear LR annealing.
//!
//! Not done: the obs clip to ±10 and reward normalisation of CleanRL's wrappers (the rewards
//! here are sparse ±1 already).
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use phantom_policy::Task;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

mod batch;
mod rollout;
mod update;
pub use batch::FirstLayer;
use batch::{Batch, Frozen, InputNorm};

use crate::controller::{Controller, Variant};
use crate::nn::{Act, Adam, Backend, Net};
use crate::tasks::{
    grid_geometry, training_grid, RewardTerm, SpawnWindow, TaskSettings, TaskSettingsArgs, VecEnv,
};

/// `phantom train stage2`: PPO on a task with a frozen Stage I controller (or direct).
#[derive(Debug, Clone, Parser)]
pub struct Stage2Args {
    /// Task.
    #[arg(long, value_parser = Task::value_parser(Task::ALL))]
    pub task: Task,
    /// Stage I output folder (controller.json + decoder.onnx), or a model folder whose
    /// decoder.onnx and ood_support.json are read back (`perception::decoder_import`); omit
    /// with --direct.
    #[arg(long)]
    pub controller: Option<PathBuf>,
    /// Direct PPO baseline: no decoder, the policy outputs (v, ω).
    #[arg(long, default_value_t = false)]
    pub direct: bool,
    /// Twin params file to train in (e.g. `phantom sysid --out`'s, calibrated from field
    /// bags); default: the default twin, which the package's `params/twin.yaml` holds. The
    /// episodes' domain randomisation is drawn on top of it.
    #[arg(long)]
    pub twin: Option<PathBuf>,
    /// Action scale (s_v, s_ω) of the direct baseline.
    #[arg(long, num_args = 2, default_values_t = [1.2f32, 3.0])]
    pub direct_scale: Vec<f32>,
    /// Output model folder (encoder.onnx + decoder.onnx, or policy.onnx).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Total environment steps.
    #[arg(long, default_value_t = 200_000)]
    pub total_timesteps: usize,
    /// Parallel environments.
    #[arg(long, default_value_t = 16)]
    pub num_envs: usize,
    /// Steps per environment per rollout.
    #[arg(long, default_value_t = 128)]
    pub num_steps: usize,
    /// Adam learning rate (annealed linearly to 0).
    #[arg(long, default_value_t = 3e-4)]
    pub learning_rate: f32,
    /// Discount γ.
    #[arg(long, default_value_t = 0.99)]
    pub gamma: f32,
    /// GAE λ.
    #[arg(long, default_value_t = 0.95)]
    pub gae_lambda: f32,
    /// Minibatches per epoch.
    #[arg(long, default_value_t = 4)]
    pub num_minibatches: usize,
    /// Epochs per rollout.
    #[arg(long, default_value_t = 10)]
    pub update_epochs: usize,
    /// Surrogate clip ε.
    #[arg(long, default_value_t = 0.2)]
    pub clip_coef: f32,
    /// Entropy coefficient c₂.
    #[arg(long, default_value_t = 0.0)]
    pub ent_coef: f32,
    /// Stop an iteration's epochs early once their mean approximate KL to the rollout policy
    /// exceeds this (CleanRL's `--target-kl`). Off by default.
    #[arg(long)]
    pub target_kl: Option<f64>,
    /// Asymmetric actor-critic (Pinto et al. 2018): the critic also sees privileged state
    /// (`tasks::Env::critic_extras`: time left, actual (v, ω), the goal in the robot frame).
    /// The exported policy is the actor alone, so the model contract does not change.
    #[arg(long, default_value_t = false)]
    pub asymmetric_critic: bool,
    /// Give the policy the last command even when the Stage I decoder is not conditioned: the
    /// decoder is exported as a conditioned one that ignores it
    /// ([`Controller::with_policy_last_action`]), so its actions are unchanged.
    #[arg(long, default_value_t = false)]
    pub policy_last_action: bool,
    /// Value coefficient c₁.
    #[arg(long, default_value_t = 0.5)]
    pub vf_coef: f32,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = 0.5)]
    pub max_grad_norm: f32,
    /// Hidden width of actor and critic (two layers).
    #[arg(long, default_value_t = 64)]
    pub hidden: usize,
    /// Initial log-std of the Gaussian head. Default: −1.0 over an LPC latent (σ ≈ 0.37, the
    /// Stage I posterior's scale rather than the prior's 1: see the module docs), 0.0 for
    /// --direct (CleanRL's).
    #[arg(long, allow_hyphen_values = true)]
    pub init_log_std: Option<f32>,
    /// Row change: reward for each waypoint of the maneuver's route reached before the goal
    /// (eq. (4)'s sparse r^g on the route; 0 = eq. (6), the goal alone). Overrides the task
    /// params' `rewards.route_waypoint`.
    #[arg(long)]
    pub route_waypoint_reward: Option<f32>,
    /// Reward for each step whose decoded command lies outside the demonstrations' support
    /// (negative: a penalty). Overrides the task params' `rewards.out_of_support`.
    #[arg(long, allow_hyphen_values = true)]
    pub out_of_support_reward: Option<f32>,
    /// Start the actor from another Stage II model's actor (`DIR/actor.json`, trained on the
    /// same frozen decoder, `DIR/decoder.onnx` byte for byte): its inputs become this task's
    /// last ones, the others start ignored (zero weights), and the observation normalisation
    /// is the identity throughout, so training starts from that model's policy exactly. For the
    /// row change from a waypoint model: its observation ends with the route's next waypoint,
    /// the waypoint task's observation. Why: a waypoint VQ-LPC policy driving on the route's
    /// waypoint alone already completes 77 of 100 full row changes
    /// (`--example row_change_feasibility`), where a categorical policy started from uniform
    /// logits never found the maneuver.
    #[arg(long)]
    pub init_actor: Option<PathBuf>,
    /// Who computes the networks' passes (`nn::Backend`): candle, or the hand-written loops
    /// the LPC bundles were trained on. Same seed and backend → same run; the two differ by
    /// rounding.
    #[arg(long, value_enum, default_value_t = Backend::DEFAULT)]
    pub backend: Backend,
    /// How the actor's and the critic's first layer read the observation: over its nonzero
    /// entries with the normalisation folded in (`sparse`: an occupancy grid is mostly empty
    /// cells, so the grid tasks' passes cost a fraction), or over the normalised dense rows
    /// through `--backend`. The same networks either way; the runs differ by rounding.
    #[arg(long, value_enum, default_value_t = FirstLayer::Sparse)]
    pub first_layer: FirstLayer,
    /// Threads computing the actor's and the critic's passes: 2 runs the two networks side by
    /// side in the rollout and the update (their gradients meet only at the global clip), 1
    /// one after the other. Default: 2 on a machine with two cores or more. A run's bytes do
    /// not depend on it.
    #[arg(long)]
    pub net_threads: Option<usize>,
    /// Continue the run in `--out` from its last checkpoint (written every
    /// [`CHECKPOINT_EVERY`] iterations): the agent, the optimisers' moments, the iteration and
    /// with it the learning-rate schedule, the curriculum stage and the success counters. The
    /// settings must be the ones the run started with. The environments start new episodes
    /// (seeded from `--seed` and the iteration), so a resumed run is deterministic but not the
    /// uninterrupted run's twin.
    #[arg(long, default_value_t = false)]
    pub resume: bool,
    /// Task params file, field size, threads.
    #[command(flatten)]
    pub task_settings: TaskSettingsArgs,
    /// Phantom / VQ-Phantom: the encoder on the pre-trained row CNN
    /// (`perception::stage2_encoder`).
    #[command(flatten)]
    pub backbone: crate::perception::stage2_encoder::BackboneArgs,
    /// Dense reversing penalty w_a of the row-change reward (6): overrides the task params'
    /// `rewards.reversing` with −w_a.
    #[arg(long)]
    pub w_a: Option<f32>,
    /// Row change: share of training episodes spawned at a random point of the nominal
    /// maneuver instead of its start (`tasks::SpawnWindow::along_path`; eval uses 0).
    #[arg(long, default_value_t = 1.0)]
    pub spawn_along_path: f64,
    /// Row change: reverse curriculum over the spawn progress (Florensa et al. 2017). Spawns
    /// start along the last (1 − this) of the maneuver, always along the path; each time an
    /// iteration's episodes succeed at `--curriculum-promote-at`, the earliest spawn moves
    /// [`CURRICULUM_STEP`] back towards the row, and once it reaches the start the
    /// `--spawn-along-path` mix (with full maneuvers) takes over. 0 = off.
    #[arg(long, default_value_t = 0.0)]
    pub spawn_curriculum: f64,
    /// Reverse curriculum: spawns start within this much progress past its frontier (1 = up to
    /// the goal; smaller spends the samples where the policy is still failing).
    #[arg(long, default_value_t = 1.0)]
    pub curriculum_window: f64,
    /// Reverse curriculum: an iteration's success rate that moves the frontier back.
    #[arg(long, default_value_t = CURRICULUM_PROMOTE_AT)]
    pub curriculum_promote_at: f64,
}

/// Default success rate of one iteration's episodes that moves the reverse curriculum one
/// step back.
pub const CURRICULUM_PROMOTE_AT: f64 = 0.7;
/// Progress the curriculum's earliest spawn moves back per promotion.
pub const CURRICULUM_STEP: f64 = 0.05;

/// The curriculum's earliest spawn after an iteration whose episodes succeeded at
/// `success_rate` (NaN when none ended): one step back at `promote_at`, 0 once
/// it gets there.
fn next_progress_min(progress_min: f64, success_rate: f64, promote_at: f64) -> f64 {
    if progress_min > 0.0 && success_rate >= promote_at {
        let next = progress_min - CURRICULUM_STEP;
        if next < 1e-9 {
            0.0
        } else {
            next
        }
    } else {
        progress_min
    }
}

/// Sets a curriculum stage's spawns: along the path from `progress_min` over the window, or
/// (`progress_min` = 0) the `--spawn-along-path` mix over the whole maneuver.
fn set_curriculum_spawns(e: &mut crate::tasks::Env, args: &Stage2Args, progress_min: f64) {
    e.spawn = if progress_min > 0.0 {
        SpawnWindow {
            along_path: 1.0,
            progress_min,
            progress_max: (progress_min + args.curriculum_window).min(1.0),
        }
    } else {
        SpawnWindow {
            along_path: args.spawn_along_path,
            ..SpawnWindow::default()
        }
    };
}

impl Stage2Args {
    /// Privileged inputs of the critic after the observation (`--asymmetric-critic`).
    fn critic_extras(&self) -> usize {
        if self.asymmetric_critic {
            crate::tasks::CRITIC_EXTRAS
        } else {
            0
        }
    }

    /// The task settings: `--task-params` (or the defaults) with the flags that override it.
    pub fn task_settings(&self) -> anyhow::Result<TaskSettings> {
        let mut s = self.task_settings.settings()?;
        if let Some(w_a) = self.w_a {
            s.rewards.reversing = -w_a;
        }
        if let Some(r) = self.route_waypoint_reward {
            s.rewards.route_waypoint = r;
        }
        if let Some(r) = self.out_of_support_reward {
            s.rewards.out_of_support = r;
        }
        s.validate()?;
        Ok(s)
    }
}

/// Default initial log-std over an LPC latent (see [`Stage2Args::init_log_std`]).
pub const LPC_INIT_LOG_STD: f32 = -1.0;

/// What PPO trains and checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Agent {
    /// Actor (the Stage II encoder): obs → latent mean / logits / raw-action mean.
    pub actor: Net,
    /// Critic: obs → value.
    pub critic: Net,
    /// Log-std of the Gaussian head (empty for categorical).
    pub log_std: Vec<f32>,
    /// Running observation mean.
    pub obs_mean: Vec<f64>,
    /// Running observation variance.
    pub obs_var: Vec<f64>,
    /// Observations counted.
    pub obs_count: f64,
    /// The normalisation stays the identity (`--init-actor`: the actor it starts from takes
    /// raw inputs).
    #[serde(default)]
    pub identity_norm: bool,
}

/// Variance floor of the observation normalisation (a grid cell that never fills would
/// otherwise get a huge weight in the baked first layer).
pub const OBS_VAR_FLOOR: f64 = 1e-2;

impl Agent {
    /// Normalisation (mean, std) as f32.
    pub fn norm(&self) -> (Vec<f32>, Vec<f32>) {
        if self.identity_norm {
            let d = self.obs_mean.len();
            return (vec![0.0; d], vec![1.0; d]);
        }
        (
            self.obs_mean.iter().map(|m| *m as f32).collect(),
            self.obs_var
                .iter()
                .map(|v| (v + OBS_VAR_FLOOR).sqrt() as f32)
                .collect(),
        )
    }

    /// Adam of the actor, the critic and the log-std, zeroed.
    fn optimisers(&self, learning_rate: f32) -> [Adam; 3] {
        [
            Adam::new(self.actor.params.len(), learning_rate),
            Adam::new(self.critic.params.len(), learning_rate),
            Adam::new(self.log_std.len(), learning_rate),
        ]
    }

    fn update_norm(&mut self, obs: &[f32]) {
        if self.identity_norm {
            return;
        }
        // Chan et al.'s parallel variance update (gym's RunningMeanStd).
        let d = self.obs_mean.len();
        let n = (obs.len() / d) as f64;
        let mut mean = vec![0.0f64; d];
        let mut var = vec![0.0f64; d];
        for x in obs.chunks_exact(d) {
            x.iter()
                .enumerate()
                .for_each(|(j, v)| mean[j] += f64::from(*v) / n);
        }
        for x in obs.chunks_exact(d) {
            x.iter()
                .enumerate()
                .for_each(|(j, v)| var[j] += (f64::from(*v) - mean[j]).powi(2) / n);
        }
        let tot = self.obs_count + n;
        for j in 0..d {
            let delta = mean[j] - self.obs_mean[j];
            let m2 = self.obs_var[j] * self.obs_count
                + var[j] * n
                + delta * delta * self.obs_count * n / tot;
            self.obs_mean[j] += delta * n / tot;
            self.obs_var[j] = m2 / tot;
        }
        self.obs_count = tot;
    }
}

/// Iterations between two checkpoints.
pub const CHECKPOINT_EVERY: usize = 20;

/// What `--resume` continues from (`checkpoint.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stage2Checkpoint {
    /// The run's settings (`Stage2Args` but `--resume` and `--out`), to refuse resuming
    /// another run.
    pub settings: String,
    /// The first iteration still to run.
    pub next_iteration: usize,
    /// Actor, critic, log-std and normalisation.
    pub agent: Agent,
    /// Adam of the actor, the critic and the log-std.
    pub optimizers: [Adam; 3],
    /// Reverse curriculum: the earliest spawn progress.
    pub progress_min: f64,
    /// Episodes finished, and those of the last 10% of training and their successes.
    pub counters: [usize; 3],
}

/// `args` as a checkpoint records them: all but `--resume`, `--out` (a run's folder may be
/// moved before it resumes), `--threads` and `--net-threads` (the run does not depend on them).
fn checkpoint_settings(args: &Stage2Args) -> String {
    format!(
        "{:?}",
        Stage2Args {
            resume: false,
            out: PathBuf::new(),
            task_settings: TaskSettingsArgs {
                threads: None,
                ..args.task_settings.clone()
            },
            net_threads: None,
            ..args.clone()
        }
    )
}

/// Seed of the environments of a run resumed at `iteration`.
fn resumed_env_seed(seed: u64, iteration: usize) -> u64 {
    seed ^ (iteration as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Final metrics of a Stage II run.
#[derive(Debug, Clone, Serialize)]
pub struct Stage2Report {
    /// Success rate of the episodes finished in the last 10% of training.
    pub train_success_rate: f64,
    /// Episodes finished.
    pub episodes: usize,
    /// Wall time, s.
    pub wall_s: f64,
}

enum Space<'a> {
    Gaussian {
        dim: usize,
        controller: Option<&'a Controller>,
    },
    Categorical {
        controller: &'a Controller,
    },
}

impl<'a> Space<'a> {
    /// The action space over `controller`'s latent or codewords, or the raw command (none).
    fn of(controller: Option<&'a Controller>) -> Self {
        match controller {
            None => Space::Gaussian {
                dim: 2,
                controller: None,
            },
            Some(c) if c.variant == Variant::Lpc => Space::Gaussian {
                dim: c.latent_dim,
                controller: Some(c),
            },
            Some(c) => Space::Categorical { controller: c },
        }
    }

    /// Width of the actor's head: the Gaussian's mean, or one logit per codeword.
    fn out_dim(&self) -> usize {
        match self {
            Space::Gaussian { dim, .. } => *dim,
            Space::Categorical { controller } => controller.codebook_size(),
        }
    }
}

/// Runs Stage II.
pub fn run(args: &Stage2Args) -> anyhow::Result<Stage2Report> {
    run_until(args, None)?.context("the run stopped before its end")
}

/// Runs Stage II, or, with `stop_after: Some(n)`, stops once iteration `n` has run and been
/// checkpointed, as an interrupted run would (no export, `None`): what a resume test needs.
/// `n` must be a multiple of [`CHECKPOINT_EVERY`].
pub fn run_until(
    args: &Stage2Args,
    stop_after: Option<usize>,
) -> anyhow::Result<Option<Stage2Report>> {
    let t0 = std::time::Instant::now();
    println!("stage2 args: {args:?}");
    args.backend.available()?;
    std::fs::create_dir_all(&args.out)?;
    let controller = load_controller(args)?;
    let space = Space::of(controller.as_ref());
    let conditioned = controller.as_ref().is_some_and(|c| c.conditioned);
    let scale = controller
        .as_ref()
        .map_or([args.direct_scale[0], args.direct_scale[1]], |c| {
            c.action_scale
        });
    let (n_env, n_steps) = (args.num_envs, args.num_steps);
    let batch = n_env * n_steps;
    let iterations = args.total_timesteps / batch;
    let mut progress_min = args.spawn_curriculum.clamp(0.0, 0.95);
    let twin = crate::twin_file::load_or_default(args.twin.as_deref())?;
    let task_settings = args.task_settings()?;
    // Judged here, not in the environment: the decoder is PPO's. Off (0) costs nothing.
    let ood_weight = task_settings.rewards.out_of_support;
    anyhow::ensure!(
        ood_weight == 0.0 || controller.is_some(),
        "rewards.out_of_support needs a decoder's support: the direct baseline has none"
    );
    let threads = args.task_settings.threads();
    let net_threads = args
        .net_threads
        .map_or_else(update::NetThreads::available, update::NetThreads);
    let configure = |e: &mut crate::tasks::Env, progress_min: f64| {
        e.set_settings(&task_settings);
        set_curriculum_spawns(e, args, progress_min);
        e.set_conditioned(conditioned);
        e.set_twin_params(&twin);
    };
    let new_envs = |seed: u64, progress_min: f64| {
        VecEnv::new(args.task, n_env, seed, |e| configure(e, progress_min)).with_threads(threads)
    };
    let mut envs = new_envs(args.seed, progress_min);
    // The nodes' observation (`CommandPath`), the last command in it when conditioned; with a
    // backbone, what its frozen part makes of it, computed once per observation.
    let grid_len = envs.envs[0].grid_observation_len();
    let backbone = args.backbone.load(envs.obs_dim, grid_len)?;
    let inputs = rollout::Inputs {
        backbone: backbone.as_ref(),
        n_env,
        obs_dim: backbone.as_ref().map_or(envs.obs_dim, |b| b.feature_dim()),
        ext_dim: args.critic_extras(),
    };
    let mut rng = Pcg64::seed_from_u64(args.seed);
    let mut agent = new_agent(args, &space, &inputs, &envs.envs[0], &mut rng)?;
    let mut opt = agent.optimisers(args.learning_rate);
    // Episodes finished, and those of the last 10% of training and their successes.
    let mut counters = [0usize; 3];
    let checkpoint_path = args.out.join("checkpoint.json");
    let mut first_iteration = 0;
    if args.resume {
        let c = read_checkpoint(&checkpoint_path, args)?;
        c.check_networks(&agent, &checkpoint_path)?;
        first_iteration = c.next_iteration;
        (agent, opt, progress_min, counters) = (c.agent, c.optimizers, c.progress_min, c.counters);
        let seed = resumed_env_seed(args.seed, first_iteration);
        rng = Pcg64::seed_from_u64(seed);
        envs = new_envs(seed, progress_min);
        println!("stage2: resuming at iteration {first_iteration} of {iterations}");
    }
    agent.actor.backend = args.backend;
    agent.critic.backend = args.backend;
    let open = |name: &str| {
        crate::resume::open_metrics(&args.out.join(name), "iteration", first_iteration)
    };
    let mut metrics = open("metrics.jsonl")?;
    // Wall-clock rates apart: `metrics.jsonl` is the same bytes for the same seed.
    let mut timings = open("timings.jsonl")?;
    let mut buf = rollout::Buffers::new(batch, n_env, &inputs, space.out_dim());
    let sampler = rollout::Sampler {
        space: &space,
        controller: controller.as_ref(),
        scale,
        ood_weight,
    };
    let ctx = RunContext {
        args,
        space: &space,
        inputs: &inputs,
        net_threads,
    };
    let pb = progress_bar(iterations, first_iteration)?;
    for it in first_iteration..iterations {
        let frac = 1.0 - it as f32 / iterations as f32;
        for o in &mut opt {
            o.lr = frac * args.learning_rate;
        }
        let actor_norm = InputNorm::new(agent.norm(), 0);
        let critic_norm = InputNorm::new(agent.norm(), inputs.ext_dim);
        let norms = (&actor_norm, &critic_norm);
        let (counts, next_value, rollout_s) =
            collect_on(&ctx, &agent, norms, &sampler, &mut envs, &mut buf, &mut rng);
        counters[0] += counts.episodes;
        if it * 10 >= iterations * 9 {
            counters[1] += counts.episodes;
            counters[2] += counts.successes;
        }
        let (adv, returns) = rollout::gae(&buf, &next_value, n_env, args.gamma, args.gae_lambda);
        let advantages = (adv.as_slice(), returns.as_slice());
        let (stats, update_s) = update_on(
            &ctx, &mut agent, &mut opt, &buf, advantages, norms, &mut rng,
        );
        agent.update_norm(&buf.obs);
        let sr = share(counts.successes, counts.episodes);
        let promoted = next_progress_min(progress_min, sr, args.curriculum_promote_at);
        if promoted != progress_min {
            progress_min = promoted;
            for e in &mut envs.envs {
                set_curriculum_spawns(e, args, progress_min);
            }
        }
        let line = metrics_line(
            it,
            batch,
            &counts,
            &stats,
            opt[0].lr,
            progress_min,
            ood_weight,
        );
        writeln!(metrics, "{line}")?;
        writeln!(
            timings,
            "{}",
            timing_line(it, batch, rollout_s, &counts, update_s)
        )?;
        pb.set_message(format!("success {sr:.2} eps {}", counts.episodes));
        pb.inc(1);
        if (it + 1) % CHECKPOINT_EVERY == 0 || it + 1 == iterations {
            let c = Stage2Checkpoint::of(args, it + 1, &agent, &opt, progress_min, counters);
            crate::resume::write_atomic(&checkpoint_path, &serde_json::to_string(&c)?)?;
            if stop_after == Some(it + 1) {
                return Ok(None);
            }
        }
    }
    pb.finish();
    export_agent(&agent, controller.as_ref(), backbone.as_ref(), args, scale)?;
    write_report(args, counters, t0).map(Some)
}

/// Writes `stage2_report.json` of a run started at `t0` whose episode `counters` are these.
fn write_report(
    args: &Stage2Args,
    [episodes, episodes_recent, successes_recent]: [usize; 3],
    t0: std::time::Instant,
) -> anyhow::Result<Stage2Report> {
    let report = Stage2Report {
        train_success_rate: if episodes_recent > 0 {
            successes_recent as f64 / episodes_recent as f64
        } else {
            0.0
        },
        episodes,
        wall_s: t0.elapsed().as_secs_f64(),
    };
    std::fs::write(
        args.out.join("stage2_report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    println!("stage2 done: {}", serde_json::to_string(&report)?);
    Ok(report)
}

/// What a run's iterations share: its settings, action space, inputs and threads.
struct RunContext<'a> {
    args: &'a Stage2Args,
    space: &'a Space<'a>,
    inputs: &'a rollout::Inputs<'a>,
    net_threads: update::NetThreads,
}

/// One iteration's rollout into `buf` by `agent`, its inputs normalised by (actor, critic)
/// `norms`: what its steps added up to, the critic's values of the states after it and the
/// rollout's seconds.
fn collect_on(
    ctx: &RunContext<'_>,
    agent: &Agent,
    (actor_norm, critic_norm): (&InputNorm, &InputNorm),
    sampler: &rollout::Sampler<'_>,
    envs: &mut VecEnv,
    buf: &mut rollout::Buffers,
    rng: &mut Pcg64,
) -> (rollout::Counts, Vec<f32>, f64) {
    let (first, inputs) = (ctx.args.first_layer, ctx.inputs);
    let rollout_start = std::time::Instant::now();
    // The networks do not change during the rollout: a sparse first layer folds once.
    let (actor_pass, critic_pass) = update::both(
        ctx.net_threads,
        || Frozen::new(first, &agent.actor, actor_norm),
        || Frozen::new(first, &agent.critic, critic_norm),
    );
    let policy = rollout::Policy {
        actor: &actor_pass,
        critic: &critic_pass,
        log_std: &agent.log_std,
        threads: ctx.net_threads,
    };
    let counts = rollout::collect(&policy, sampler, inputs, envs, buf, ctx.args.num_steps, rng);
    let rollout_s = rollout_start.elapsed().as_secs_f64();
    // The bootstrap value of GAE.
    let next_rows = inputs.critic_rows(
        &inputs.observe(&envs.obs),
        &inputs.extras(envs),
        ctx.inputs.n_env,
    );
    (counts, critic_pass.predict(&next_rows), rollout_s)
}

/// The PPO update on one iteration's rollout `buf` with its (advantages, returns), the
/// networks' inputs normalised by (actor, critic) `norms`; its statistics and seconds (the
/// epochs, not the rows' preparation).
fn update_on(
    ctx: &RunContext<'_>,
    agent: &mut Agent,
    opt: &mut [Adam; 3],
    buf: &rollout::Buffers,
    (advantages, returns): (&[f32], &[f32]),
    (actor_norm, critic_norm): (&InputNorm, &InputNorm),
    rng: &mut Pcg64,
) -> (update::UpdateStats, f64) {
    let (args, first) = (ctx.args, ctx.args.first_layer);
    let batch = buf.logp.len();
    let (actor_batch, critic_batch) = update::both(
        ctx.net_threads,
        || Batch::new(first, &buf.obs, actor_norm),
        || {
            let rows = ctx.inputs.critic_rows(&buf.obs, &buf.ext, batch);
            Batch::new(first, &rows, critic_norm)
        },
    );
    let update_start = std::time::Instant::now();
    let rollout = update::Rollout {
        actor_batch: &actor_batch,
        critic_batch: &critic_batch,
        actor_norm,
        critic_norm,
        actions: &buf.act,
        logp: &buf.logp,
        advantages,
        values: &buf.val,
        returns,
    };
    let [opt_a, opt_c, opt_s] = opt;
    let optimisers = update::Optimisers {
        actor: opt_a,
        critic: opt_c,
        log_std: opt_s,
    };
    let mb = batch / args.num_minibatches;
    let stats = update::optimise(
        agent,
        optimisers,
        ctx.space,
        &rollout,
        args,
        ctx.net_threads,
        mb,
        rng,
    );
    (stats, update_start.elapsed().as_secs_f64())
}

/// Iteration `it`'s line of `timings.jsonl`: the wall-clock rates `metrics.jsonl` leaves out.
fn timing_line(
    it: usize,
    batch: usize,
    rollout_s: f64,
    counts: &rollout::Counts,
    update_s: f64,
) -> serde_json::Value {
    serde_json::json!({
        "iteration": it,
        "rollout_env_steps_per_s": batch as f64 / rollout_s.max(1e-9),
        "env_step_share": counts.env_step_s / rollout_s.max(1e-9),
        "rollout_s": rollout_s,
        "update_s": update_s,
    })
}

/// The progress bar of a run of `iterations` at `first`.
fn progress_bar(iterations: usize, first: usize) -> anyhow::Result<ProgressBar> {
    let pb = ProgressBar::new(iterations as u64);
    pb.set_style(ProgressStyle::with_template(
        "stage2 {bar:40} {pos}/{len} {msg} [{elapsed}<{eta}]",
    )?);
    pb.set_position(first as u64);
    Ok(pb)
}

/// `n` of `of`, NaN when `of` is 0 (no episode ended).
fn share(n: usize, of: usize) -> f64 {
    if of > 0 {
        n as f64 / of as f64
    } else {
        f64::NAN
    }
}

/// Iteration `it`'s line of `metrics.jsonl`.
fn metrics_line(
    it: usize,
    batch: usize,
    counts: &rollout::Counts,
    stats: &update::UpdateStats,
    learning_rate: f32,
    progress_min: f64,
    ood_weight: f32,
) -> serde_json::Value {
    let nm = stats.minibatches.max(1) as f64;
    let of_episodes = |n: usize| share(n, counts.episodes);
    let mut line = serde_json::json!({
        "iteration": it, "global_step": (it + 1) * batch,
        "charts/success_rate": of_episodes(counts.successes), "charts/episodes": counts.episodes,
        "charts/collision_rate": of_episodes(counts.collisions),
        "charts/timeout_rate": of_episodes(counts.timeouts),
        "charts/reward_per_step": counts.return_sum / batch as f64,
        "charts/learning_rate": learning_rate, "charts/spawn_progress_min": progress_min,
        "losses/policy_loss": stats.policy_loss / nm, "losses/value_loss": stats.value_loss / nm,
        "losses/entropy": stats.entropy / nm, "losses/approx_kl": stats.approx_kl / nm,
        "losses/clipfrac": stats.clipfrac / nm,
    });
    if ood_weight != 0.0 {
        line["charts/out_of_support_rate"] = (counts.out_of_support as f64 / batch as f64).into();
    }
    for (term, sum) in RewardTerm::ALL.into_iter().zip(counts.term_sums) {
        line[format!("rewards/{}", term.name())] = (sum / batch as f64).into();
    }
    line
}

/// The Stage I controller of `--controller` (none with `--direct`), giving the policy the
/// last command with `--policy-last-action`.
fn load_controller(args: &Stage2Args) -> anyhow::Result<Option<Controller>> {
    Ok(match (&args.controller, args.direct) {
        (_, true) => None,
        (Some(dir), false) => {
            let c = crate::perception::decoder_import::load_controller(dir)?;
            Some(if args.policy_last_action {
                c.with_policy_last_action()
            } else {
                c
            })
        }
        (None, false) => anyhow::bail!("--controller DIR (Stage I output) or --direct"),
    })
}

/// The actor and the critic of a new run (or `--init-actor`'s actor), from `rng`, with the
/// normalisation at its start; `env` is one of the run's environments.
fn new_agent(
    args: &Stage2Args,
    space: &Space<'_>,
    inputs: &rollout::Inputs<'_>,
    env: &crate::tasks::Env,
    rng: &mut Pcg64,
) -> anyhow::Result<Agent> {
    let (h, out_dim) = (args.hidden, space.out_dim());
    let (obs_dim, ext_dim) = (inputs.obs_dim, inputs.ext_dim);
    let (mut actor, mut critic) = match inputs.backbone {
        Some(b) if ext_dim == 0 => (b.network(h, out_dim, 0.01, rng), b.network(h, 1, 1.0, rng)),
        Some(_) => anyhow::bail!("--backbone with --asymmetric-critic is not supported"),
        None => (
            Net::new(&[obs_dim, h, h, out_dim], Act::Tanh, 0.01, rng),
            Net::new(&[obs_dim + ext_dim, h, h, 1], Act::Tanh, 1.0, rng),
        ),
    };
    // A grid observation with more inputs after it (the row change's waypoint, the last
    // action): each group starts with an equal share of the first layer.
    let grid_len = env.grid_observation_len();
    if inputs.backbone.is_none() && grid_len > 0 && obs_dim > grid_len {
        let mut groups = env.observation_builder().part_ranges();
        actor.balance_input_groups(&groups);
        if ext_dim > 0 {
            groups.push(obs_dim..obs_dim + ext_dim);
        }
        critic.balance_input_groups(&groups);
    }
    let mut agent = Agent {
        actor,
        critic,
        log_std: match space {
            Space::Gaussian { dim, controller } => {
                let default = if controller.is_some() {
                    LPC_INIT_LOG_STD
                } else {
                    0.0
                };
                vec![args.init_log_std.unwrap_or(default); *dim]
            }
            Space::Categorical { .. } => Vec::new(),
        },
        obs_mean: vec![0.0; obs_dim],
        obs_var: vec![1.0; obs_dim],
        obs_count: 1e-4,
        identity_norm: inputs.backbone.is_some_and(|b| b.identity_norm()),
    };
    // A resumed run's actor comes from its checkpoint (DIR may be gone by then).
    if let Some(dir) = args.init_actor.as_ref().filter(|_| !args.resume) {
        agent.actor = initial_actor(dir, args, obs_dim, out_dim)?;
        agent.identity_norm = true;
    }
    Ok(agent)
}

impl Stage2Checkpoint {
    /// The run of `args` before iteration `next_iteration`.
    fn of(
        args: &Stage2Args,
        next_iteration: usize,
        agent: &Agent,
        optimizers: &[Adam; 3],
        progress_min: f64,
        counters: [usize; 3],
    ) -> Self {
        Self {
            settings: checkpoint_settings(args),
            next_iteration,
            agent: agent.clone(),
            optimizers: optimizers.clone(),
            progress_min,
            counters,
        }
    }

    /// Refuses a checkpoint whose networks are not the shapes `agent`'s run builds.
    fn check_networks(&self, agent: &Agent, path: &Path) -> anyhow::Result<()> {
        let c = &self.agent;
        if c.actor.sizes != agent.actor.sizes || c.critic.sizes != agent.critic.sizes {
            anyhow::bail!(
                "--resume: {} holds nets {:?} / {:?}, this run builds {:?} / {:?}",
                path.display(),
                c.actor.sizes,
                c.critic.sizes,
                agent.actor.sizes,
                agent.critic.sizes
            );
        }
        Ok(())
    }
}

/// The checkpoint `--resume` continues from, refused when it is another run's.
fn read_checkpoint(path: &Path, args: &Stage2Args) -> anyhow::Result<Stage2Checkpoint> {
    crate::resume::read_checkpoint(
        path,
        "Stage II",
        &checkpoint_settings(args),
        |c: &Stage2Checkpoint| &c.settings,
    )
}

/// `--init-actor DIR`: DIR's actor on the last inputs of an `obs_dim`-wide observation.
fn initial_actor(
    dir: &Path,
    args: &Stage2Args,
    obs_dim: usize,
    out_dim: usize,
) -> anyhow::Result<Net> {
    let read =
        |p: PathBuf| std::fs::read(&p).with_context(|| format!("--init-actor: {}", p.display()));
    let controller = args
        .controller
        .as_ref()
        .context("--init-actor needs --controller (the decoder both actors drive)")?;
    if read(dir.join("decoder.onnx"))? != read(controller.join("decoder.onnx"))? {
        anyhow::bail!(
            "--init-actor {}: its decoder.onnx is not the one of --controller {}; an actor only \
             carries over on the decoder it was trained on",
            dir.display(),
            controller.display()
        );
    }
    let from: Net = serde_json::from_slice(&read(dir.join("actor.json"))?)
        .with_context(|| format!("--init-actor: {}/actor.json", dir.display()))?;
    let want_hidden = [args.hidden, args.hidden];
    let n = from.sizes.len();
    if n != 4
        || from.sizes[1..3] != want_hidden
        || from.sizes[3] != out_dim
        || from.sizes[0] > obs_dim
    {
        anyhow::bail!(
            "--init-actor {}: its actor is {:?}; this task needs [≤ {obs_dim}, {}, {}, {out_dim}]",
            dir.display(),
            from.sizes,
            args.hidden,
            args.hidden
        );
    }
    Ok(from.with_inputs_at(obs_dim - from.sizes[0], obs_dim))
}

/// Writes the model folder: `encoder.onnx` + `decoder.onnx` (or `policy.onnx` for direct),
/// with the normalisation baked in, and `ood_support.json` for `phantom eval`.
fn export_agent(
    agent: &Agent,
    controller: Option<&Controller>,
    backbone: Option<&crate::perception::stage2_encoder::Stage2Backbone>,
    args: &Stage2Args,
    scale: [f32; 2],
) -> anyhow::Result<()> {
    let (mean, std) = agent.norm();
    let actor = agent.actor.with_input_normalization(&mean, &std);
    let task = args.task;
    let grid = task.has_grid().then(|| grid_geometry(&training_grid()));
    match (controller, backbone) {
        (Some(c), Some(b)) => {
            crate::perception::symmetric_export::write(b, &actor, c, task, grid, &args.out)?;
            crate::controller::write_support(c, &args.out)?;
        }
        (None, Some(_)) => anyhow::bail!("--backbone needs --controller (Phantom is on a decoder)"),
        (controller, None) => match controller {
            Some(c) => {
                crate::export::write_encoder(
                    &actor,
                    &crate::export::encoder_contract(c, task, grid),
                    &args.out.join("encoder.onnx"),
                )?;
                crate::export::write_decoder(c, &args.out.join("decoder.onnx"))?;
                crate::controller::write_support(c, &args.out)?;
            }
            None => {
                crate::export::write_direct(
                    &actor,
                    &crate::export::direct_contract(task, grid, scale),
                    &args.out.join("policy.onnx"),
                )?;
                if let Some(dir) = &args.controller {
                    crate::controller::write_support(
                        &Controller::load(&dir.join("controller.json"))?,
                        &args.out,
                    )?;
                }
            }
        },
    }
    if let Some(b) = backbone {
        std::fs::write(args.out.join("backbone.json"), serde_json::to_string(b)?)?;
    }
    std::fs::write(args.out.join("actor.json"), serde_json::to_string(&actor)?)?;
    Ok(())
}

/// Softmax with the max subtracted.
pub fn softmax(x: &[f32]) -> Vec<f32> {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curriculum_moves_back_only_on_success_and_stops_at_the_start() {
        assert_eq!(next_progress_min(0.8, 0.69, 0.7), 0.8);
        assert_eq!(next_progress_min(0.8, f64::NAN, 0.7), 0.8);
        assert!((next_progress_min(0.8, 0.7, 0.7) - 0.75).abs() < 1e-12);
        // 0.8 − 16 steps of 0.05 lands on 0 exactly, not on −1e-16 or 1e-16.
        let mut u = 0.8;
        for _ in 0..16 {
            u = next_progress_min(u, 1.0, 0.7);
        }
        assert_eq!(u, 0.0);
        assert_eq!(next_progress_min(0.0, 1.0, 0.7), 0.0);
    }

    #[test]
    fn an_initial_actor_is_its_source_policy_on_the_last_inputs_and_only_on_its_decoder() {
        use clap::Parser;
        let tmp = tempfile::tempdir().expect("tempdir");
        let (from, stage1, other) = (
            tmp.path().join("waypoint"),
            tmp.path().join("stage1"),
            tmp.path().join("other"),
        );
        for (d, decoder) in [(&from, "A"), (&stage1, "A"), (&other, "B")] {
            std::fs::create_dir_all(d).expect("dir");
            std::fs::write(d.join("decoder.onnx"), decoder).expect("decoder");
        }
        let mut rng = Pcg64::seed_from_u64(9);
        let source = Net::new(&[2, 64, 64, 32], Act::Tanh, 0.01, &mut rng);
        let json = serde_json::to_string(&source).expect("json");
        std::fs::write(from.join("actor.json"), json).expect("actor");
        let args = |controller: &Path| {
            Stage2Args::parse_from([
                "stage2".as_ref(),
                "--task".as_ref(),
                "row-change".as_ref(),
                "--out".as_ref(),
                "x".as_ref(),
                "--controller".as_ref(),
                controller.as_os_str(),
            ])
        };
        let actor = initial_actor(&from, &args(&stage1), 10, 32).expect("same decoder");
        assert_eq!(actor.sizes, [10, 64, 64, 32]);
        for grid in [[0.0f32; 8], [1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0]] {
            let waypoint = [0.8f32, 0.3];
            let x: Vec<f32> = grid.iter().chain(&waypoint).copied().collect();
            assert_eq!(actor.predict(&x, 1), source.predict(&waypoint, 1));
        }
        let err = initial_actor(&from, &args(&other), 10, 32).expect_err("another decoder");
        assert!(
            err.to_string().contains("not the one of --controller"),
            "{err}"
        );
        let err = initial_actor(&from, &args(&stage1), 10, 16).expect_err("another codebook");
        assert!(err.to_string().contains("[2, 64, 64, 32]"), "{err}");
    }

    #[test]
    fn curriculum_spawns_cover_the_window_then_the_whole_maneuver() {
        use clap::Parser;
        let args = Stage2Args::parse_from([
            "stage2",
            "--task",
            "row-change",
            "--out",
            "x",
            "--direct",
            "--spawn-along-path",
            "0.5",
            "--curriculum-window",
            "0.3",
        ]);
        let mut rng = Pcg64::seed_from_u64(1);
        let mut e =
            crate::tasks::Env::new(Task::ROW_CHANGE, &crate::tasks::training_grid(), &mut rng);
        set_curriculum_spawns(&mut e, &args, 0.6);
        assert_eq!((e.spawn.along_path, e.spawn.progress_min), (1.0, 0.6));
        assert!((e.spawn.progress_max - 0.9).abs() < 1e-12);
        set_curriculum_spawns(&mut e, &args, 0.0);
        assert_eq!(
            (
                e.spawn.along_path,
                e.spawn.progress_min,
                e.spawn.progress_max
            ),
            (0.5, 0.0, 1.0)
        );
    }
}
