//! Stage II tasks in the twin, with the sparse rewards of eq. (4)–(6) and their domain
//! randomization (thesis §2.3). One [`Env`] = one robot: the world every task shares (the
//! randomized twin, the field, the LiDAR emulation and grid, the nodes' command path) and one
//! task's rules ([`TaskRules`]: [`waypoint`], [`under_canopy`], [`row_change`]). [`VecEnv`]
//! steps many (auto-reset) over threads; each environment has its own RNG stream, so a seed
//! gives the same rollouts for any thread count.
//!
//! Per episode the twin is drawn as [`EpisodeRandomization`] says ([`RandomizedTwin`], the
//! robot Stage I's twin mode drives too): wheel-slip efficiencies, a constant external force,
//! random yaw-rate impulses; the grid tasks draw the field and the LiDAR's noise too.
//! [`TaskSettings`] (a params file) holds it with the reward weights.
mod randomized_twin;
mod rewards;
pub mod row_change;
mod rules;
mod settings;
pub mod under_canopy;
pub mod waypoint;

use phantom_core::grid::{GridBuilder, GridSettings, Levelling};
use phantom_core::route::Pose2 as RoutePose;
use phantom_core::safety::{SafetySettings, VelocityCommand};
use phantom_core::twin::{TwinInput, TwinParams, TwinState};
use phantom_core::world::{Field, FieldSettings, GoalRegion, LidarEmulator, LidarSettings, Pose2};
use phantom_policy::{CommandPath, GridGeometry, ObservationBuilder, Task};
use rand::RngExt;
use rand_pcg::Pcg64;

pub use randomized_twin::{RandomizedTwin, RandomizedTwinSnapshot};
pub use rewards::{RewardTerm, RewardTerms, RewardWeights};
pub use row_change::{row_change_expert, ROW_CHANGE_STRAY_M, ROW_CHANGE_TIME_LIMIT_S};
pub use rules::{Ending, Scene, SpawnWindow, StepFacts, TaskRules};
pub use settings::{EpisodeRandomization, TaskSettings, TaskSettingsArgs};
pub use waypoint::{WAYPOINT_DEADLINE_S, WAYPOINT_EPISODE_S, WAYPOINT_TOLERANCE_M};

use settings::draw;

/// Policy period, s (10 Hz).
pub const CONTROL_DT_S: f64 = 0.1;
/// Twin integration step, s.
pub const TWIN_DT_S: f64 = 0.02;

/// The grid the grid tasks train with: 3 bands × 24 × 24 cells of 0.125 m, robot-centred.
pub fn training_grid() -> GridSettings {
    GridSettings {
        resolution_m: 0.125,
        cells_x: 24,
        cells_y: 24,
        origin_x_m: -1.5,
        origin_y_m: -1.5,
        ..GridSettings::default()
    }
}

/// Its contract geometry.
pub fn grid_geometry(g: &GridSettings) -> GridGeometry {
    GridGeometry {
        resolution_m: g.resolution_m as f32,
        cells_x: g.cells_x,
        cells_y: g.cells_y,
        channels: g.height_bands_m.len() as u32,
    }
}

/// Its contract origin and height bands.
pub fn grid_frame(g: &GridSettings) -> phantom_policy::GridFrame {
    phantom_policy::GridFrame {
        origin_x_m: g.origin_x_m,
        origin_y_m: g.origin_y_m,
        height_bands_m: g.height_bands_m.clone(),
    }
}

/// Makes a task's rules for one environment.
pub type MakeRules = fn() -> Box<dyn TaskRules>;

/// Each task's rules: the training side of the task registry (`phantom_policy::task`). A
/// new task adds its file and its entry here.
pub const RULES: &[(Task, MakeRules)] = &[
    (Task::WAYPOINT, || Box::<waypoint::WaypointRules>::default()),
    (Task::UNDER_CANOPY, || {
        Box::<under_canopy::UnderCanopyRules>::default()
    }),
    (Task::ROW_CHANGE, || {
        Box::<row_change::RowChangeRules>::default()
    }),
];

/// The rules of `task` (every task of `Task::ALL` has them: `tests::every_task_has_rules`).
pub fn rules_of(task: Task) -> MakeRules {
    RULES
        .iter()
        .find(|(t, _)| *t == task)
        .map(|(_, make)| *make)
        .unwrap_or_else(|| panic!("{task} has no training rules in phantom_train::tasks::RULES"))
}

/// Length of [`Env::critic_extras`].
pub const CRITIC_EXTRAS: usize = 5;

/// Result of one step.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepOut {
    /// Reward: the sum of [`StepOut::rewards`].
    pub reward: f32,
    /// The reward by term.
    pub rewards: RewardTerms,
    /// Episode over (terminal).
    pub done: bool,
    /// Episode over and succeeded.
    pub success: bool,
    /// Episode over by a collision of the footprint (grid tasks).
    pub collided: bool,
    /// Episode over by its time limit, or by a waypoint not reached in time.
    pub timed_out: bool,
    /// The (v [m/s], ω [rad/s]) the twin was given: the action after the node's safety
    /// filter. A conditioned decoder's `last_action` is this, as in the node, which feeds back
    /// the command it published, not the policy's proposal.
    pub commanded: [f32; 2],
}

/// One robot in one task.
#[derive(Debug)]
pub struct Env {
    task: Task,
    rules: Box<dyn TaskRules>,
    settings: TaskSettings,
    /// The episode's twin, drawn from the one [`Env::set_twin_params`] gives.
    twin: RandomizedTwin,
    t_s: f64,
    /// Grid tasks: the episode's field.
    field: Option<Field>,
    /// The nodes' command path: the observation (grid, route waypoint, last command) and the
    /// safety filter between the policy and the twin (see [`node_safety_settings`]); reset
    /// with each episode.
    path: CommandPath,
    lidar: LidarEmulator,
    grid: GridBuilder,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
    /// Row change: where along the maneuver episodes start.
    pub spawn: SpawnWindow,
}

fn lidar_of(dr: &EpisodeRandomization) -> LidarEmulator {
    LidarEmulator::new(LidarSettings {
        range_noise_std_m: dr.lidar_noise_std_m,
        dropout_probability: dr.lidar_dropout,
        ..LidarSettings::default()
    })
    .expect("validated randomization gives valid lidar settings")
}

/// A grid task's field, drawn as `settings` say (4 rows, the pose, spacing and curvature
/// drawn), and the corridor the episode drives in.
pub fn random_field(settings: &TaskSettings, rng: &mut Pcg64) -> (Field, u32) {
    let dr = &settings.randomization;
    let mut fs = FieldSettings {
        pose: Pose2 {
            x_m: draw(rng, dr.field_offset_m),
            y_m: draw(rng, dr.field_offset_m),
            theta_rad: draw(rng, dr.row_heading_rad),
        },
        rows: 4,
        row_spacing_m: draw(rng, dr.row_spacing_m),
        row_length_m: settings.row_length_m,
        row_curvature_per_m: draw(rng, dr.row_curvature_per_m),
        ..FieldSettings::default()
    };
    fs.obstacles.count = settings.obstacles;
    fs.obstacles.diameter_m = dr.obstacle_diameter_m;
    fs.obstacles.lateral_offset_m = dr.obstacle_lateral_offset_m;
    let field = Field::generate(&fs, rng).expect("randomized field settings are valid");
    let k = rng.random_range(0..field.corridors() - 1);
    (field, k)
}

/// Places the twin at rest at `at`, offset across it by up to ±`lat_max_m` and turned by up to
/// ±`yaw_max_rad`; returns the pose.
pub(crate) fn place_near(
    twin: &mut RandomizedTwin,
    at: Pose2,
    lat_max_m: f64,
    yaw_max_rad: f64,
    rng: &mut Pcg64,
) -> Pose2 {
    let (sin, cos) = at.theta_rad.sin_cos();
    let lat = rng.random_range(-lat_max_m..lat_max_m);
    let pose = Pose2 {
        x_m: at.x_m - sin * lat,
        y_m: at.y_m + cos * lat,
        theta_rad: at.theta_rad + rng.random_range(-yaw_max_rad..yaw_max_rad),
    };
    twin.set_state(TwinState::at_rest(pose));
    pose
}

/// How a grid task's step ends: a collision first, then the goal, then `timed_out`.
pub(crate) fn grid_task_ending(
    step: &StepFacts,
    goal: &GoalRegion,
    timed_out: bool,
    w: &RewardWeights,
    out: &mut RewardTerms,
) -> Ending {
    if step.collided {
        out.earn(w, RewardTerm::Collision, 1.0);
        Ending::Collision
    } else if goal.contains(step.pose.x_m, step.pose.y_m) {
        out.earn(w, RewardTerm::GoalReached, 1.0);
        Ending::Success
    } else if timed_out {
        out.earn(w, RewardTerm::TimeOut, 1.0);
        Ending::TimeOut
    } else {
        Ending::Running
    }
}

impl Env {
    /// A new environment with the default [`TaskSettings`] (call [`Env::reset`] before
    /// stepping).
    pub fn new(task: Task, grid: &GridSettings, rng: &mut Pcg64) -> Self {
        Self::with_rules(task, rules_of(task)(), grid, rng)
    }

    /// [`Env::new`] with the rules given, not looked up in [`RULES`] (a task of a test).
    pub fn with_rules(
        task: Task,
        rules: Box<dyn TaskRules>,
        grid: &GridSettings,
        rng: &mut Pcg64,
    ) -> Self {
        let settings = TaskSettings::default();
        Self {
            task,
            rules,
            twin: RandomizedTwin::new(TwinParams::default(), &settings.randomization, rng),
            lidar: lidar_of(&settings.randomization),
            settings,
            t_s: 0.0,
            field: None,
            path: CommandPath::new(task, &grid_geometry(grid), false, node_safety_settings())
                .expect("the nodes' default safety settings are valid"),
            grid: GridBuilder::new(grid.clone()).expect("training grid settings are valid"),
            ranges: Vec::new(),
            points: Vec::new(),
            spawn: SpawnWindow::default(),
        }
    }

    /// The rewards, randomization and fields of the next episodes (validated:
    /// [`TaskSettings::validate`]).
    pub fn set_settings(&mut self, settings: &TaskSettings) {
        self.lidar = lidar_of(&settings.randomization);
        self.settings = settings.clone();
    }

    /// The task settings.
    pub fn settings(&self) -> &TaskSettings {
        &self.settings
    }

    /// The twin's state (pose and body velocities): what a privileged expert sees.
    pub fn twin_state(&self) -> &TwinState {
        self.twin.state()
    }

    /// Privileged state for an asymmetric critic (never the policy's input): the share of
    /// the episode's time left (of the waypoint's deadline in the waypoint task), the twin's
    /// actual (v, ω), and the goal's position in the robot frame (grid tasks; 0 for waypoint,
    /// whose observation already is that).
    pub fn critic_extras(&self, out: &mut [f32]) {
        let s = self.twin.state();
        let left = self.rules.time_left(self.t_s);
        let (sin, cos) = s.theta_rad.sin_cos();
        let goal = match self.rules.goal() {
            Some([gx, gy]) => {
                let (dx, dy) = (gx - s.x_m, gy - s.y_m);
                [cos * dx + sin * dy, -sin * dx + cos * dy]
            }
            None => [0.0; 2],
        };
        let x = [left, s.v_m_s, s.omega_rad_s, goal[0], goal[1]];
        for (o, v) in out.iter_mut().zip(x) {
            *o = v as f32;
        }
    }

    /// The last scan, lidar-frame points (grid tasks): what the current observation's grid
    /// was built from.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// The grid tasks' field of the current episode.
    pub fn field(&self) -> Option<&Field> {
        self.field.as_ref()
    }

    /// Row change: the route of the current episode, as the `row_change` node builds it.
    pub fn row_change_route(&self) -> Option<&phantom_core::row_change_route::RowChangeRoute> {
        self.rules.row_change_route()
    }

    /// Length of the grid part of the observation (0 for a task without a grid).
    pub fn grid_observation_len(&self) -> usize {
        if self.task.has_grid() {
            self.grid.grid().observation_len()
        } else {
            0
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.path.observation_builder().len()
    }

    /// The twin the next episodes randomise (default: `TwinParams::default()`; a calibrated
    /// one from `--twin`, `crate::twin_file`). Its effects must be valid.
    pub fn set_twin_params(&mut self, params: &TwinParams) {
        self.twin.set_base(params);
    }

    /// Whether the observation ends with the last command (a conditioned decoder's, or a
    /// policy given it anyway). Set before the first reset.
    pub fn set_conditioned(&mut self, conditioned: bool) {
        let grid = grid_geometry(self.grid.settings());
        self.path = CommandPath::new(self.task, &grid, conditioned, node_safety_settings())
            .expect("the nodes' default safety settings are valid");
    }

    /// The observation's parts (their index ranges, e.g. for input groups).
    pub fn observation_builder(&self) -> &ObservationBuilder {
        self.path.observation_builder()
    }

    /// The last command the twin was given in this episode (zero at its start): a
    /// conditioned decoder's `last_action`.
    pub fn last_action(&self) -> [f32; 2] {
        self.path.last_action()
    }

    /// The robot's pose in the world.
    pub fn pose(&self) -> Pose2 {
        self.twin.pose()
    }

    /// Starts a new randomized episode and writes the first observation.
    pub fn reset(&mut self, rng: &mut Pcg64, obs: &mut [f32]) {
        self.twin.redraw(&self.settings.randomization, rng);
        self.path.reset();
        self.t_s = 0.0;
        self.field = None;
        self.rules.spawn(
            Scene {
                twin: &mut self.twin,
                field: &mut self.field,
                settings: &self.settings,
                spawn: &self.spawn,
            },
            rng,
        );
        self.observe(rng, obs);
    }

    fn observe(&mut self, rng: &mut Pcg64, obs: &mut [f32]) {
        let pose = self.pose();
        if let Some(field) = &self.field {
            self.lidar.scan(
                field.index(),
                &pose,
                rng,
                &mut self.ranges,
                &mut self.points,
            );
            let g = self.grid.build_from_points(
                self.points.iter().copied(),
                &Levelling::NONE,
                (self.t_s * 1e9) as u64,
            );
            g.write_observation(self.path.observation_mut().grid_mut())
                .expect("the observation has the grid's length");
        }
        self.rules.observe(pose, self.path.observation_mut());
        obs.copy_from_slice(self.path.observation());
    }

    /// Applies (v [m/s], ω [rad/s]) for one control period and writes the next observation
    /// (of the new episode when this one ended).
    pub fn step(&mut self, action: [f32; 2], rng: &mut Pcg64, obs: &mut [f32]) -> StepOut {
        let (limited, _) = self.path.command(
            Some(VelocityCommand::new(
                f64::from(action[0]),
                f64::from(action[1]),
            )),
            (self.t_s * 1e9).round() as u64,
        );
        let cmd = TwinInput {
            v_m_s: limited.v_m_s,
            omega_rad_s: limited.omega_rad_s,
        };
        let collided = self.twin.control_period(cmd, self.field.as_ref(), rng);
        self.t_s += CONTROL_DT_S;
        let facts = StepFacts {
            pose: self.pose(),
            t_s: self.t_s,
            collided,
            proposed: action,
        };
        let mut rewards = RewardTerms::default();
        let ending = self
            .rules
            .judge(&facts, &self.settings.rewards, &mut rewards);
        let out = StepOut {
            reward: rewards.total(),
            rewards,
            done: ending != Ending::Running,
            success: ending == Ending::Success,
            collided: ending == Ending::Collision,
            timed_out: ending == Ending::TimeOut,
            commanded: [cmd.v_m_s as f32, cmd.omega_rad_s as f32],
        };
        if out.done {
            self.reset(rng, obs);
        } else {
            self.observe(rng, obs);
        }
        out
    }
}

/// The nodes' safety filter as the twin tasks run it: the default limits of the nodes'
/// params files (|v| ≤ 1.2 m/s, |ω| ≤ 6 rad/s, 1.5 m/s², 8 rad/s²) and no input checks (the
/// twin's inputs are never stale). Every task trains and evaluates with it in the loop, so the
/// twin gets what the robot would: the first row-change model, trained without it, chattered
/// (70 % of its commands at |ω| > 0.62 rad/s) and completed 36 of 60 maneuvers with the node's
/// rate limits applied against 0.96 without.
pub fn node_safety_settings() -> SafetySettings {
    SafetySettings {
        required_inputs: Vec::new(),
        ..SafetySettings::default()
    }
}

/// The odometry-frame pose type of `phantom_core::route`.
pub(crate) fn route_pose(p: Pose2) -> RoutePose {
    RoutePose {
        x_m: p.x_m,
        y_m: p.y_m,
        yaw_rad: p.theta_rad,
    }
}

/// The RNG stream of environment (or Stage I agent) `i` of a run seeded with `seed`.
pub fn env_stream(seed: u64, i: usize) -> Pcg64 {
    use rand::SeedableRng;
    Pcg64::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(i as u64))
}

/// Several environments, each with its own RNG stream, stepped over threads.
#[derive(Debug)]
pub struct VecEnv {
    /// The environments.
    pub envs: Vec<Env>,
    rngs: Vec<Pcg64>,
    /// Current observations `[n, obs_dim]`.
    pub obs: Vec<f32>,
    /// Observation length.
    pub obs_dim: usize,
    threads: usize,
}

/// Threads stepping the environments by default: 1. A Stage II iteration on the grid tasks
/// spends ≈ 7 % of its time in the rollout and ≈ 16 % of that in the environments, the rest in
/// the networks, whose passes already use every core: a second stepping thread made the
/// rollouts 0.65× as fast on 2 cores (`cargo bench -p phantom_train --bench
/// stage2_env_steps`). More threads pay where there are more cores than the networks use.
pub fn default_threads() -> usize {
    1
}

impl VecEnv {
    /// `n` environments of `task`, seeded from `seed` ([`env_stream`]), configured by
    /// `configure` before their first episode, stepped on [`default_threads`].
    pub fn new(task: Task, n: usize, seed: u64, configure: impl Fn(&mut Env)) -> Self {
        Self::with_rules(task, rules_of(task), n, seed, configure)
    }

    /// [`VecEnv::new`] with the rules `rules` makes, not looked up in [`RULES`].
    pub fn with_rules(
        task: Task,
        rules: MakeRules,
        n: usize,
        seed: u64,
        configure: impl Fn(&mut Env),
    ) -> Self {
        let grid = training_grid();
        let mut rngs: Vec<Pcg64> = (0..n).map(|i| env_stream(seed, i)).collect();
        let mut envs: Vec<Env> = rngs
            .iter_mut()
            .map(|r| Env::with_rules(task, rules(), &grid, r))
            .collect();
        envs.iter_mut().for_each(&configure);
        let obs_dim = envs[0].obs_dim();
        let mut obs = vec![0.0; n * obs_dim];
        for (i, e) in envs.iter_mut().enumerate() {
            e.reset(&mut rngs[i], &mut obs[i * obs_dim..(i + 1) * obs_dim]);
        }
        Self {
            envs,
            rngs,
            obs,
            obs_dim,
            threads: default_threads(),
        }
    }

    /// Steps over `threads` threads (at least 1); the rollouts do not depend on it.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// [`Env::critic_extras`] of every environment, `[n, CRITIC_EXTRAS]`.
    pub fn critic_extras(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.envs.len() * CRITIC_EXTRAS];
        for (e, o) in self.envs.iter().zip(out.chunks_exact_mut(CRITIC_EXTRAS)) {
            e.critic_extras(o);
        }
        out
    }

    /// Steps every environment with its action (physical units).
    pub fn step(&mut self, actions: &[[f32; 2]]) -> Vec<StepOut> {
        let (n, d) = (self.envs.len(), self.obs_dim);
        assert_eq!(actions.len(), n, "one action per environment");
        let mut outs = vec![StepOut::default(); n];
        let per = n.div_ceil(self.threads.min(n).max(1)).max(1);
        let work = |envs: &mut [Env],
                    rngs: &mut [Pcg64],
                    obs: &mut [f32],
                    actions: &[[f32; 2]],
                    outs: &mut [StepOut]| {
            for (j, e) in envs.iter_mut().enumerate() {
                outs[j] = e.step(actions[j], &mut rngs[j], &mut obs[j * d..(j + 1) * d]);
            }
        };
        let mut chunks = self
            .envs
            .chunks_mut(per)
            .zip(self.rngs.chunks_mut(per))
            .zip(self.obs.chunks_mut(per * d))
            .zip(actions.chunks(per).zip(outs.chunks_mut(per)));
        let Some((((e0, r0), o0), (a0, s0))) = chunks.next() else {
            return outs;
        };
        std::thread::scope(|s| {
            for (((e, r), o), (a, out)) in chunks {
                s.spawn(move || work(e, r, o, a, out));
            }
            work(e0, r0, o0, a0, s0);
        });
        outs
    }
}

#[cfg(test)]
mod tests;
