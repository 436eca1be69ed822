//! Stage I in the twin (thesis §2.2): the controller drives the twin with domain randomisation
//! along the demonstration episodes, and is trained on what it sees there.
//!
//! Each agent drives its own [`RandomizedTwin`], the robot Stage II's tasks drive, with its own
//! RNG stream (seeded from the run's seed and the agent's index, [`crate::tasks::env_stream`]).
//! Per episode it is redrawn as the `randomization` of `--task-params` says (the file
//! `phantom train stage2 --task-params` reads, so one file randomizes both stages: wheel-slip
//! efficiencies, a constant external force, yaw-rate impulses once per control period; the
//! field and LiDAR ranges have nothing to act on here), on the twin of `--twin`. A random
//! training episode is chosen and starts at the frame of the expert's first non-zero action,
//! the agent placed in the expert's odometry frame at a random offset from the expert's pose at
//! that frame (uniform ±`spawn_offset_m` along and across its heading, ±`spawn_heading_rad` in
//! heading). Why small: the loss' label is the expert's action a*_t of the frame whatever the
//! agent's pose, not a correction, so a start offset is a perturbation the label never answers;
//! kept within a few times the expert's own closed-loop tracking error (the NMPC tracks its
//! route to 0.02–0.04 m RMS in the twin) it varies the start without teaching the encoder to
//! ignore the reference. Measured (`docs/experiments.md`, seeds 1–3): ±0.2 m / ±0.2 rad instead
//! drove 41/63/36% of the held-out references vs 75/54/41% — no clear gain, so the smaller
//! default stays.
//!
//! The decoder's actions reach the twin through the nodes' safety filter
//! ([`node_safety_settings`]: |v| ≤ 1.2 m/s, |ω| ≤ 6 rad/s, 1.5 m/s², 8 rad/s²), as in Stage II
//! and on the robot, where every command a decoder proposes passes it: a controller that learnt
//! to track its reference without the rate limits would meet them first in Stage II. The
//! filtered command is what the agent's past actions (and a conditioned decoder's a_prev) hold,
//! as the recorded demonstrations hold the commands the expert's node published. An episode's
//! filter starts as a node's that has been sending zero to the standing robot: the first action
//! ramps up from rest.
//!
//! At each of the episode's frames (the expert's command stamps, i.e. its control rate: 5 Hz
//! NMPC, 10 Hz row change) the encoder sees the agent's own last [`PAST_ACTIONS`] commands, its
//! twin body velocities (v, ω), and the expert's positions [`FUTURE_HORIZONS_S`] ahead, in the
//! agent's frame — the same input layout as the BC samples ([`crate::dataset`]). The command
//! drives the twin, [`TWIN_DT_S`] substep by substep, until the next frame; the loss is
//! [`Trainer::accumulate`]'s loss (1) or (2) against a*_t, accumulated over agents and frames
//! until a minibatch is full, then one Adam step. An episode ends (another is chosen) when the
//! dataset has no future reference left, or, unlike the thesis, when the agent is farther than
//! `reset_drift_m` from the expert's path.
//!
//! [`closed_loop`] is the check that matters for a controller trained this way: the encoder +
//! decoder (mean latent / nearest codeword) driving the twin with DR on held-out episodes'
//! references; distance to the expert's path (nearest point of its odometry polyline) per frame.
use std::collections::BTreeMap;
use std::io::Write;

use indicatif::{ProgressBar, ProgressStyle};
use phantom_core::safety::{SafetyFilter, VelocityCommand};
use phantom_core::twin::{TwinInput, TwinState};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::{
    decoder_input, nearest, validate, Checkpoints, Model, Scaling, Stage1Args, Stage1Checkpoint,
    Trainer, CHECKPOINT_EVERY,
};
use crate::controller::Variant;
use crate::dataset::{ExpertEpisode, FUTURE_HORIZONS_S, INPUT_DIM, PAST_ACTIONS};
use crate::tasks::{
    env_stream, node_safety_settings, EpisodeRandomization, RandomizedTwin, RandomizedTwinSnapshot,
    TaskSettings, CONTROL_DT_S, TWIN_DT_S,
};

/// Seed offset of the held-out closed-loop runs (training uses the run's seed).
const CLOSED_LOOP_SEED: u64 = 1_000_003;
/// Half-width of the window of the expert's path searched for the nearest point, odometry
/// samples (5 s at 50 Hz): a route that comes back near itself is not matched to a later pass.
const PATH_WINDOW: usize = 250;

type Pose = [f64; 3];

fn compose(a: Pose, b: Pose) -> Pose {
    let (s, c) = a[2].sin_cos();
    [
        a[0] + c * b[0] - s * b[1],
        a[1] + s * b[0] + c * b[1],
        a[2] + b[2],
    ]
}

fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round() as u64
}

/// The training split, normalised, as [`crate::stage1::run`] built it.
pub(crate) struct TrainData<'a> {
    /// `[n, INPUT_DIM]` normalised encoder inputs of every sample.
    pub(crate) inputs: &'a [f32],
    /// `[n, 2]` raw targets.
    pub(crate) targets: &'a [f32],
    /// `[n, 2]` raw previous expert actions.
    pub(crate) prevs: &'a [f32],
    /// Training sample rows (dead-code restarts).
    pub(crate) train: &'a [usize],
    /// Validation sample rows.
    pub(crate) val: &'a [usize],
}

impl TrainData<'_> {
    /// [`validate`] on these validation rows: reconstruction MSE, RMSE of v and ω, codes used.
    pub(crate) fn validate(
        &self,
        m: &Model,
        args: &Stage1Args,
        scale: [f32; 2],
    ) -> (f64, [f64; 2], usize) {
        validate(
            m,
            args,
            self.inputs,
            self.targets,
            self.prevs,
            self.val,
            scale,
        )
    }
}

/// Where an agent is along its expert episode.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Agent {
    active: bool,
    episode: usize,
    frame: usize,
    steps_left: usize,
    /// Own past commands (after the safety filter), most recent first, physical units.
    past: [[f32; 2]; PAST_ACTIONS],
    /// The command the twin holds until the next frame.
    cmd: TwinInput,
    /// The agent's clock (its safety filter's), ns.
    t_ns: u64,
    /// Σ squared path distance, frames, largest distance of this episode.
    sq_sum: f64,
    frames: usize,
    max_dist: f64,
}

/// The robot an agent drives: its randomized twin, its RNG stream (the twin's draws and
/// impulses) and the nodes' safety filter in front of it.
#[derive(Debug, Clone)]
struct Robot {
    twin: RandomizedTwin,
    rng: Pcg64,
    filter: SafetyFilter,
}

/// A [`Robot`] in a checkpoint.
#[derive(Serialize, Deserialize)]
struct RobotCheckpoint {
    twin: RandomizedTwinSnapshot,
    rng: Pcg64,
    filter: SafetyFilter,
}

/// Twin mode's part of a [`Stage1Checkpoint`], taken between two twin substeps at the end of
/// an epoch: the agents mid-episode, their robots, and the loop's counters.
#[derive(Serialize, Deserialize)]
pub(crate) struct TwinCheckpoint {
    agents: Vec<Agent>,
    robots: Vec<RobotCheckpoint>,
    /// Frames trained on, frames in the pending minibatch, epochs done.
    done: usize,
    in_batch: usize,
    epochs: usize,
}

/// Agents in the twin, each following one expert episode.
struct Rollout<'a> {
    agents: Vec<Agent>,
    robots: Vec<Robot>,
    randomization: EpisodeRandomization,
    episodes: &'a [ExpertEpisode],
    spawn_offset_m: f64,
    spawn_heading_rad: f64,
}

impl<'a> Rollout<'a> {
    /// `envs` agents on the twin of `--twin`, randomized as `--task-params` says, their
    /// streams seeded from `seed`.
    fn new(
        envs: usize,
        seed: u64,
        episodes: &'a [ExpertEpisode],
        args: &Stage1Args,
    ) -> anyhow::Result<Self> {
        let base = crate::twin_file::load_or_default(args.twin.as_deref())?;
        let randomization =
            TaskSettings::load_or_default(args.task_params.as_deref())?.randomization;
        let filter = SafetyFilter::new(node_safety_settings())?;
        let robots = (0..envs)
            .map(|i| {
                let mut rng = env_stream(seed, i);
                Robot {
                    twin: RandomizedTwin::new(base.clone(), &randomization, &mut rng),
                    rng,
                    filter: filter.clone(),
                }
            })
            .collect();
        Ok(Self {
            agents: vec![Agent::default(); envs],
            robots,
            randomization,
            episodes,
            spawn_offset_m: args.spawn_offset_m,
            spawn_heading_rad: args.spawn_heading_rad,
        })
    }

    /// Agent `i` starts `episode`: its twin redrawn and placed at a random offset from the
    /// expert's start, its filter as a node's that has sent the standing robot zero for a
    /// control period.
    fn start(&mut self, i: usize, episode: usize, rng: &mut Pcg64) {
        let r = &mut self.robots[i];
        r.twin.redraw(&self.randomization, &mut r.rng);
        let ep = &self.episodes[episode];
        let e0 = ep.pose_at(ep.frames[0].0);
        let mut u = |r: f64| r * (2.0 * rng.random::<f64>() - 1.0);
        let offset = [
            u(self.spawn_offset_m),
            u(self.spawn_offset_m),
            u(self.spawn_heading_rad),
        ];
        let [x_m, y_m, theta_rad] = compose(e0, offset);
        r.twin.set_state(TwinState {
            x_m,
            y_m,
            theta_rad,
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        });
        r.filter.reset();
        r.filter.continue_from(VelocityCommand::ZERO, 0);
        self.agents[i] = Agent {
            active: true,
            episode,
            t_ns: ns(CONTROL_DT_S),
            ..Agent::default()
        };
    }

    /// Agents waiting for an action.
    fn due(&self) -> Vec<usize> {
        (0..self.agents.len())
            .filter(|&i| self.agents[i].active && self.agents[i].steps_left == 0)
            .collect()
    }

    fn frame(&self, i: usize) -> (u64, [f64; 2]) {
        let a = &self.agents[i];
        self.episodes[a.episode].frames[a.frame]
    }

    /// True when agent `i`'s frame still has the full future reference.
    fn has_future(&self, i: usize) -> bool {
        let a = &self.agents[i];
        let ep = &self.episodes[a.episode];
        a.frame < ep.frames.len() && ep.has_future(ep.frames[a.frame].0)
    }

    /// Agent `i`'s pose in its expert episode's frame (the frame its twin drives in).
    fn pose(&self, i: usize) -> Pose {
        let s = self.robots[i].twin.state();
        [s.x_m, s.y_m, s.theta_rad]
    }

    /// Encoder input of agent `i` at its frame (physical units).
    fn observe(&self, i: usize) -> [f32; INPUT_DIM] {
        let a = &self.agents[i];
        let ep = &self.episodes[a.episode];
        let s = self.robots[i].twin.state();
        let p = self.pose(i);
        let t = self.frame(i).0;
        let mut x = [0.0f32; INPUT_DIM];
        for (k, prev) in a.past.iter().enumerate() {
            x[2 * k..2 * k + 2].copy_from_slice(prev);
        }
        x[2 * PAST_ACTIONS] = s.v_m_s as f32;
        x[2 * PAST_ACTIONS + 1] = s.omega_rad_s as f32;
        let (sin, cos) = p[2].sin_cos();
        for (k, h) in FUTURE_HORIZONS_S.iter().enumerate() {
            let f = ep.pose_at(t + (h * 1e9) as u64);
            let (dx, dy) = (f[0] - p[0], f[1] - p[1]);
            let j = 2 * PAST_ACTIONS + 2 + 2 * k;
            x[j] = (cos * dx + sin * dy) as f32;
            x[j + 1] = (-sin * dx + cos * dy) as f32;
        }
        x
    }

    /// Distance from agent `i` to the nearest point of its expert's path, m; recorded.
    fn path_distance(&mut self, i: usize) -> f64 {
        let p = self.pose(i);
        let ep = &self.episodes[self.agents[i].episode];
        let k = ep.odom_index(self.frame(i).0);
        let lo = k.saturating_sub(PATH_WINDOW);
        let hi = (k + PATH_WINDOW).min(ep.poses.len() - 1);
        let mut best = f64::INFINITY;
        for w in ep.poses[lo..=hi].windows(2) {
            best = best.min(segment_distance([p[0], p[1]], w[0], w[1]));
        }
        if lo == hi {
            best = (p[0] - ep.poses[lo][0]).hypot(p[1] - ep.poses[lo][1]);
        }
        let a = &mut self.agents[i];
        a.sq_sum += best * best;
        a.frames += 1;
        a.max_dist = a.max_dist.max(best);
        best
    }

    /// Agent `i` proposes `action` (physical); the safety filter's command drives its twin
    /// until its next frame.
    fn act(&mut self, i: usize, action: [f32; 2]) {
        let (t, _) = self.frame(i);
        let a = &mut self.agents[i];
        let frames = &self.episodes[a.episode].frames;
        let gap_ns = match (frames.get(a.frame + 1), a.frame.checked_sub(1)) {
            (Some(next), _) => next.0 - t,
            (None, Some(prev)) => t - frames[prev].0,
            (None, None) => ns(TWIN_DT_S),
        };
        a.steps_left = ((gap_ns as f64 * 1e-9 / TWIN_DT_S).round() as usize).max(1);
        let proposed = VelocityCommand::new(f64::from(action[0]), f64::from(action[1]));
        let (cmd, _) = self.robots[i].filter.filter(proposed, a.t_ns);
        a.past.rotate_right(1);
        a.past[0] = [cmd.v_m_s as f32, cmd.omega_rad_s as f32];
        a.frame += 1;
        a.cmd = TwinInput::new(cmd.v_m_s, cmd.omega_rad_s);
    }

    /// Steps every active agent's twin by one substep.
    fn step(&mut self) {
        for (a, r) in self.agents.iter_mut().zip(&mut self.robots) {
            if a.active {
                r.twin.substep(a.cmd, None, &mut r.rng);
                a.steps_left = a.steps_left.saturating_sub(1);
                a.t_ns += ns(TWIN_DT_S);
            }
        }
    }

    /// The agents and their robots, for a checkpoint.
    fn snapshot(&self) -> anyhow::Result<(Vec<Agent>, Vec<RobotCheckpoint>)> {
        let robots = self
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                Ok(RobotCheckpoint {
                    twin: r
                        .twin
                        .snapshot()
                        .map_err(|e| anyhow::anyhow!("agent {i}: {e}"))?,
                    rng: r.rng.clone(),
                    filter: r.filter.clone(),
                })
            })
            .collect::<anyhow::Result<_>>()?;
        Ok((self.agents.clone(), robots))
    }

    /// Continues from a [`snapshot`](Self::snapshot) of a rollout of as many agents.
    fn restore(&mut self, agents: Vec<Agent>, robots: Vec<RobotCheckpoint>) {
        for (r, c) in self.robots.iter_mut().zip(robots) {
            r.twin.restore(&c.twin);
            r.rng = c.rng;
            r.filter = c.filter;
        }
        self.agents = agents;
    }
}

fn segment_distance(p: [f64; 2], a: Pose, b: Pose) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len2 = ex * ex + ey * ey;
    let s = if len2 > 0.0 {
        (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - s * ex).hypot(p[1] - a[1] - s * ey)
}

/// Episodes an agent can start: a frame with the full future reference at its start.
fn usable(episodes: &[ExpertEpisode], pick: &[usize]) -> Vec<usize> {
    pick.iter()
        .copied()
        .filter(|&e| {
            let ep = &episodes[e];
            ep.frames.first().is_some_and(|f| ep.has_future(f.0))
        })
        .collect()
}

/// Saves the run as it stands after epoch `epoch` ended (`done` frames, `in_batch` of them
/// not yet stepped); true when `ck` says the run stops here.
fn save_checkpoint(
    ro: &Rollout<'_>,
    ck: &Checkpoints,
    m: &Model,
    tr: &Trainer,
    data: &TrainData<'_>,
    rng: &Pcg64,
    (done, in_batch, epoch): (usize, usize, usize),
) -> anyhow::Result<bool> {
    let (agents, robots) = ro.snapshot()?;
    let c = Stage1Checkpoint {
        settings: ck.settings.clone(),
        data: ck.data,
        next_epoch: epoch,
        model: m.clone(),
        trainer: tr.clone(),
        train: data.train.to_vec(),
        rng: rng.clone(),
        twin: Some(TwinCheckpoint {
            agents,
            robots,
            done,
            in_batch,
            epochs: epoch,
        }),
    };
    ck.save(&c)
}

/// Trains `m` in the twin on the episodes `train_episodes` (see the module docs), from
/// `resume` when given, checkpointing every [`CHECKPOINT_EVERY`] epochs; returns the last
/// validation (reconstruction MSE, RMSE of v and ω, codes used) on `data.val`, or `None`
/// when `ck` stopped the run at a checkpoint.
#[allow(clippy::too_many_arguments)]
pub(crate) fn train(
    m: &mut Model,
    tr: &mut Trainer,
    args: &Stage1Args,
    episodes: &[ExpertEpisode],
    train_episodes: &[usize],
    scaling: &Scaling,
    data: &TrainData<'_>,
    metrics: &mut std::fs::File,
    rng: &mut Pcg64,
    ck: &Checkpoints,
    resume: Option<TwinCheckpoint>,
) -> anyhow::Result<Option<(f64, [f64; 2], usize)>> {
    let pool = usable(episodes, train_episodes);
    anyhow::ensure!(
        !pool.is_empty(),
        "no training episode with 1 s of reference"
    );
    let total = args.frames.unwrap_or(args.epochs * data.train.len());
    let frames_per_epoch = data.train.len().max(1);
    let mut ro = Rollout::new(args.num_envs, args.seed, episodes, args)?;
    let (mut done, mut in_batch, mut in_epoch, mut epoch) = (0usize, 0usize, 0usize, 0usize);
    // The epoch's counters start at zero on a resume too: a checkpoint is taken as an epoch
    // ends.
    let (mut completed, mut drift_resets, mut sq_dist, mut dist_frames) = (0, 0, 0.0f64, 0usize);
    match resume {
        Some(c) => {
            anyhow::ensure!(
                c.agents.len() == args.num_envs
                    && c.robots.len() == args.num_envs
                    && c.agents.iter().all(|a| a.episode < episodes.len()
                        && a.frame <= episodes[a.episode].frames.len()),
                "--resume: the checkpoint's agents do not fit this run's episodes"
            );
            ro.restore(c.agents, c.robots);
            (done, in_batch, epoch) = (c.done, c.in_batch, c.epochs);
            println!("stage1 twin: resuming at epoch {epoch}, frame {done} of {total}");
        }
        None => {
            for i in 0..args.num_envs {
                let e = pool[rng.random_range(0..pool.len())];
                ro.start(i, e, rng);
            }
        }
    }
    let pb = ProgressBar::new(total as u64);
    pb.set_style(ProgressStyle::with_template(
        "stage1 twin {bar:40} {pos}/{len} frames {msg} [{elapsed}<{eta}]",
    )?);
    pb.set_position(done.min(total) as u64);
    let scale = scaling.action;
    let val = |m: &Model| data.validate(m, args, scale);
    let mut last_val = val(m);
    (tr.sum_recon, tr.sum_latent) = (0.0, 0.0);
    while done < total {
        let due = ro.due();
        let mut x = Vec::with_capacity(due.len() * INPUT_DIM);
        let (mut y, mut ap) = (Vec::new(), Vec::new());
        for &i in &due {
            // An episode out of reference ends; one off the path is restarted.
            if !ro.has_future(i) {
                completed += 1;
                let e = pool[rng.random_range(0..pool.len())];
                ro.start(i, e, rng);
            }
            let dist = ro.path_distance(i);
            sq_dist += dist * dist;
            dist_frames += 1;
            if args.reset_drift_m > 0.0 && dist > args.reset_drift_m {
                drift_resets += 1;
                let e = pool[rng.random_range(0..pool.len())];
                ro.start(i, e, rng);
            }
            x.extend(scaling.input(&ro.observe(i)));
            let a_star = ro.frame(i).1;
            y.extend([a_star[0] as f32 / scale[0], a_star[1] as f32 / scale[1]]);
            let prev = ro.agents[i].past[0];
            ap.extend([prev[0] / scale[0], prev[1] / scale[1]]);
        }
        let b = due.len();
        if b > 0 {
            let a = tr.accumulate(m, args, x, &y, &ap, b, 1.0, rng);
            for (k, &i) in due.iter().enumerate() {
                ro.act(i, [a[2 * k] * scale[0], a[2 * k + 1] * scale[1]]);
            }
            done += b;
            in_batch += b;
            in_epoch += b;
            pb.inc(b as u64);
        }
        if in_batch >= args.batch_size || (done >= total && in_batch > 0) {
            tr.step(m, args, 1.0 / in_batch as f32);
            in_batch = 0;
        }
        let epoch_ends = in_epoch >= frames_per_epoch || done >= total;
        if epoch_ends {
            tr.restart_dead_codes(m, args, data.inputs, data.train, rng);
            last_val = val(m);
            let recon = tr.sum_recon / in_epoch.max(1) as f64;
            let line = serde_json::json!({
                "epoch": epoch,
                "frames": done,
                "losses/recon": recon,
                "losses/latent": tr.sum_latent / in_epoch.max(1) as f64,
                "losses/val_recon": last_val.0,
                "charts/val_rmse_v": last_val.1[0],
                "charts/val_rmse_omega": last_val.1[1],
                "charts/codes_used": last_val.2,
                "charts/episodes_completed": completed,
                "charts/drift_resets": drift_resets,
                "charts/rms_path_m": (sq_dist / dist_frames.max(1) as f64).sqrt(),
            });
            writeln!(metrics, "{line}")?;
            pb.set_message(format!(
                "recon {recon:.4} val {:.4} path {:.3} m",
                last_val.0,
                (sq_dist / dist_frames.max(1) as f64).sqrt()
            ));
            (tr.sum_recon, tr.sum_latent, in_epoch) = (0.0, 0.0, 0);
            (completed, drift_resets, sq_dist, dist_frames) = (0, 0, 0.0, 0);
            epoch += 1;
        }
        ro.step();
        if epoch_ends
            && epoch % CHECKPOINT_EVERY == 0
            && save_checkpoint(&ro, ck, m, tr, data, rng, (done, in_batch, epoch))?
        {
            pb.abandon();
            return Ok(None);
        }
    }
    pb.finish();
    Ok(Some(last_val))
}

/// Closed-loop imitation on held-out episodes.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoop {
    /// Runs: held-out episodes × DR draws.
    pub runs: usize,
    /// Runs that reached the end of the reference without leaving the path by more than the
    /// drift limit.
    pub completed: usize,
    /// `completed / runs`.
    pub completed_share: f64,
    /// RMS distance to the expert's path over every frame of every run (up to a failure), m.
    pub rms_path_m: f64,
    /// Mean over runs of the largest distance to the path, m.
    pub mean_max_path_m: f64,
    /// Mean over runs of the share of the episode's frames driven before the end or a failure.
    pub mean_progress: f64,
    /// Per expert kind (`nmpc`, `row_change`): runs, completed, RMS path distance.
    pub by_expert: BTreeMap<String, (usize, usize, f64)>,
}

/// The encoder + decoder (mean latent, or the nearest codeword) driving the twin with DR from
/// the reference of each of `held_out` episodes, `closed_loop_repeats` draws each, seeded
/// apart from training.
pub(crate) fn closed_loop(
    m: &Model,
    args: &Stage1Args,
    episodes: &[ExpertEpisode],
    held_out: &[usize],
    scaling: &Scaling,
) -> anyhow::Result<ClosedLoop> {
    let runs: Vec<usize> = usable(episodes, held_out)
        .into_iter()
        .flat_map(|e| std::iter::repeat_n(e, args.closed_loop_repeats))
        .collect();
    anyhow::ensure!(!runs.is_empty(), "no held-out episode to drive");
    let seed = args.seed.wrapping_add(CLOSED_LOOP_SEED);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut ro = Rollout::new(runs.len(), seed, episodes, args)?;
    for (i, &e) in runs.iter().enumerate() {
        ro.start(i, e, &mut rng);
    }
    let (d, scale) = (args.latent_dim, scaling.action);
    let mut completed = vec![false; runs.len()];
    while ro.agents.iter().any(|a| a.active) {
        let mut acting = Vec::new();
        for i in ro.due() {
            if !ro.has_future(i) {
                completed[i] = true;
                ro.agents[i].active = false;
            } else if ro.path_distance(i) > args.drift_limit_m {
                ro.agents[i].active = false;
            } else {
                acting.push(i);
            }
        }
        if !acting.is_empty() {
            let b = acting.len();
            let x: Vec<f32> = acting
                .iter()
                .flat_map(|&i| scaling.input(&ro.observe(i)))
                .collect();
            let o = m.enc.predict(&x, b);
            let eo = o.len() / b;
            let mut z = vec![0.0f32; b * d];
            for r in 0..b {
                let or = &o[r * eo..(r + 1) * eo];
                if args.variant == Variant::VqLpc {
                    let k = nearest(&m.codebook, d, or);
                    z[r * d..(r + 1) * d].copy_from_slice(&m.codebook[k * d..(k + 1) * d]);
                } else {
                    z[r * d..(r + 1) * d].copy_from_slice(&or[..d]);
                }
            }
            let ap: Vec<f32> = acting
                .iter()
                .flat_map(|&i| {
                    let p = ro.agents[i].past[0];
                    [p[0] / scale[0], p[1] / scale[1]]
                })
                .collect();
            let a = m
                .dec
                .predict(&decoder_input(&z, &ap, b, d, args.conditioned), b);
            for (k, &i) in acting.iter().enumerate() {
                ro.act(i, [a[2 * k] * scale[0], a[2 * k + 1] * scale[1]]);
            }
        }
        ro.step();
    }
    let (mut sq, mut frames, mut max_sum, mut progress) = (0.0, 0usize, 0.0, 0.0);
    let mut by_expert: BTreeMap<String, (usize, usize, f64, usize)> = BTreeMap::new();
    for (i, a) in ro.agents.iter().enumerate() {
        sq += a.sq_sum;
        frames += a.frames;
        max_sum += a.max_dist;
        let ep = &episodes[runs[i]];
        let usable = ep.frames.iter().filter(|f| ep.has_future(f.0)).count();
        progress += if completed[i] {
            1.0
        } else {
            a.frame as f64 / usable.max(1) as f64
        };
        let kind = episodes[runs[i]]
            .name
            .split('/')
            .next()
            .unwrap_or("")
            .to_string();
        let k = by_expert.entry(kind).or_default();
        k.0 += 1;
        k.1 += usize::from(completed[i]);
        k.2 += a.sq_sum;
        k.3 += a.frames;
    }
    let done = completed.iter().filter(|c| **c).count();
    Ok(ClosedLoop {
        runs: runs.len(),
        completed: done,
        completed_share: done as f64 / runs.len() as f64,
        rms_path_m: (sq / frames.max(1) as f64).sqrt(),
        mean_max_path_m: max_sum / runs.len() as f64,
        mean_progress: progress / runs.len() as f64,
        by_expert: by_expert
            .into_iter()
            .map(|(k, v)| (k, (v.0, v.1, (v.2 / v.3.max(1) as f64).sqrt())))
            .collect(),
    })
}

/// The weaving demonstrations the Stage I tests share with `train/tests/stage1_resume.rs`.
#[cfg(test)]
#[path = "../../tests/common/weave.rs"]
mod weave;

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::dataset::Dataset;
    use crate::stage1::{run_on, Stage1Mode};

    fn demos() -> Dataset {
        let mut ds = Dataset::default();
        for (name, odom, cmds) in super::weave::episodes() {
            ds.push_episode(&name, odom, cmds);
        }
        ds
    }

    fn args(out: &std::path::Path, extra: &[&str]) -> Stage1Args {
        let mut argv = vec![
            "stage1",
            "--bags",
            "unused.mcap",
            "--out",
            out.to_str().unwrap_or_default(),
            "--mode",
            "twin",
            "--hidden",
            "16",
            "--num-envs",
            "6",
            "--frames",
            "3000",
            "--batch-size",
            "32",
            "--holdout-every",
            "4",
            "--closed-loop-repeats",
            "2",
            "--seed",
            "7",
        ];
        argv.extend_from_slice(extra);
        Stage1Args::parse_from(argv)
    }

    #[test]
    fn twin_mode_is_deterministic_and_its_loss_decreases() {
        let ds = demos();
        assert_eq!(ds.expert_episodes.len(), 4);
        assert!(ds.expert_episodes.iter().all(|e| e.frames[0].1 != [0.0; 2]));
        let dir = tempfile::tempdir().expect("tempdir");
        let run = |name: &str| {
            let a = args(&dir.path().join(name), &[]);
            let r = run_on(&a, &ds, std::time::Instant::now()).expect("stage1 twin");
            let ckpt = std::fs::read(a.out.join("checkpoint.json")).expect("checkpoint");
            let metrics = std::fs::read_to_string(a.out.join("metrics.jsonl")).expect("metrics");
            (r, ckpt, metrics)
        };
        let (ra, ca, ma) = run("a");
        let (rb, cb, mb) = run("b");
        assert_eq!(ra.mode, Stage1Mode::Twin);
        assert_eq!(ca, cb, "same seed, different weights");
        assert_eq!(ma, mb);
        assert_eq!(ra.val_rmse, rb.val_rmse);
        let cl = ra.closed_loop.expect("closed loop ran");
        assert_eq!(cl.runs, 2, "one held-out episode × 2 draws");
        let recon: Vec<f64> = ma
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).expect("json line");
                v["losses/recon"].as_f64().expect("recon")
            })
            .collect();
        assert!(recon.len() >= 10, "{} epochs", recon.len());
        let (first, last) = (recon[0], recon[recon.len() - 1]);
        assert!(
            last < 0.5 * first,
            "training loss did not decrease: {first} -> {last}"
        );
    }

    #[test]
    fn twin_mode_randomizes_its_twins_as_its_task_params_say() {
        let ds = demos();
        let dir = tempfile::tempdir().expect("tempdir");
        let still = dir.path().join("still.yaml");
        std::fs::write(
            &still,
            "randomization:\n  v_efficiency: [1.0, 1.0]\n  omega_efficiency: [1.0, 1.0]\n  \
             force_x_n: [0.0, 0.0]\n  force_y_n: [0.0, 0.0]\n  impulse_probability: 0.0\n",
        )
        .expect("write");
        // Six agents from the same pose, the same proposals for 4 s of the same episode.
        let ends = |extra: &[&str]| -> Vec<TwinState> {
            let mut argv = vec!["--spawn-offset-m", "0", "--spawn-heading-rad", "0"];
            argv.extend_from_slice(extra);
            let a = args(dir.path(), &argv);
            let mut ro = Rollout::new(6, 7, &ds.expert_episodes, &a).expect("rollout");
            let mut rng = Pcg64::seed_from_u64(1);
            for i in 0..6 {
                ro.start(i, 0, &mut rng);
            }
            for _ in 0..200 {
                for i in ro.due() {
                    ro.act(i, [0.6, 0.8]);
                }
                ro.step();
            }
            ro.robots.iter().map(|r| *r.twin.state()).collect()
        };
        // The defaults draw each agent its own slip, force and kicks from its own stream.
        let drawn = ends(&[]);
        for (i, a) in drawn.iter().enumerate() {
            for b in &drawn[i + 1..] {
                assert_ne!(a, b, "two agents drove the same twin");
            }
        }
        assert_eq!(drawn, ends(&[]), "the same seed, other twins");
        // Without randomization every agent drives the base twin.
        let same = ends(&["--task-params", still.to_str().unwrap_or_default()]);
        assert!(same.iter().all(|s| *s == same[0]), "{same:?}");
        assert!(!drawn.contains(&same[0]));
        // A bad file is refused, naming its field.
        let bad = dir.path().join("bad.yaml");
        std::fs::write(&bad, "randomization:\n  impulse_probability: 2.0\n").expect("write");
        let a = args(
            &dir.path().join("bad"),
            &["--task-params", bad.to_str().unwrap_or_default()],
        );
        let e = run_on(&a, &ds, std::time::Instant::now()).expect_err("bad task params");
        assert!(format!("{e:#}").contains("impulse_probability"), "{e:#}");
    }

    #[test]
    fn poses_compose() {
        let a = [1.0, -2.0, 0.7];
        assert_eq!(compose(a, [0.0; 3]), a);
        // Turning back by the heading and stepping back along it returns to the origin.
        let (s, c) = a[2].sin_cos();
        let back = compose(a, [-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]]);
        assert!(back.iter().all(|v| v.abs() < 1e-12), "{back:?}");
        // A point 1 m ahead of a robot at (1, 1) facing +y is at (1, 2).
        let p = compose([1.0, 1.0, std::f64::consts::FRAC_PI_2], [1.0, 0.0, 0.0]);
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12);
    }
}
