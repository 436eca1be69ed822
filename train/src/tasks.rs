//! Stage II tasks in the twin, with the sparse rewards of eq. (4)–(6), and their domain
//! randomization (thesis §2.3). One environment = one robot; [`VecEnv`] steps many in order
//! (CleanRL's `SyncVectorEnv`, auto-reset), so a seed gives the same rollouts.
//!
//! - **waypoint**, eq. (4): R = w_g r^g + w_t r^t. Spawn at a random pose; a waypoint 1–2.5 m
//!   ahead (legs turn by ±0.8 rad, as `phantom sim`'s routes); r^g = 1 on reaching one (within
//!   [`WAYPOINT_TOLERANCE_M`]) and the next is spawned; r^t = −1 when one is not reached within
//!   [`WAYPOINT_DEADLINE_S`] (fail). Success: 20 s without missing one. Observation: the
//!   current waypoint in the robot frame, `Route::observation` (what the waypoint node feeds).
//! - **under_canopy**, eq. (5): R = w_g r^g + w_c r^c + w_t r^t. A randomized field (row
//!   spacing, curvature, row pose, stem jitter and gaps, obstacle diameter), spawn at a corridor
//!   entry with random lateral offset and heading, goal a disk past the row end; collision of
//!   the footprint or time-out end it. Observation: the 2D multi-channel LiDAR emulation (range
//!   noise, dropout) through the node's `GridBuilder` and `write_observation`.
//! - **row_change**, eq. (6): R = w_a r^a + w_g r^g + w_c r^c. The maneuver starts
//!   [`ROW_CHANGE_START_M`] before a corridor's end; the goal is a disk inside the neighbour
//!   corridor on the left (`Field::next_row_goal`); collision or the time limit end it. A
//!   time-out is weighed as a collision (−1), as in eq. (5): eq. (6) prints no r^t, but the
//!   thesis ends both grid tasks "negatively (collision or time-out)", and with a time-out
//!   worth 0 the policy learns to wait in the headland rather than risk the row's mouth
//!   (measured: 20 % training success after 250k steps, every failure a time-out). r^a is the
//!   dense penalty on reversing (w_a, 0 by default). Spawn range (the thesis' "range of agent's spawning position"): with probability
//!   [`Env::spawn_along_path`] the episode starts at a uniformly drawn point of the nominal
//!   maneuver ([`row_change_path`]: out of the row, a half circle over the headland, into the
//!   neighbour) instead of at its start. Training uses it (a full 180° turn is never found by
//!   per-step exploration noise, so without it no episode ever reaches the goal); `phantom
//!   eval` runs the full maneuver only (0).
//!
//! Twin DR per episode (as Stage I): wheel-slip efficiencies, a constant external force, and
//! random yaw-rate impulses.
use phantom_core::expert::{RowChange, RowChangeSettings};
use phantom_core::grid::{GridBuilder, GridSettings, Levelling};
use phantom_core::route::{Pose2 as RoutePose, Route};
use phantom_core::row_change_route::{RowChangeRoute, RowChangeRouteSettings};
use phantom_core::safety::{SafetySettings, VelocityCommand};
use phantom_core::twin::{EffectName, Twin, TwinInput, TwinParams, TwinState};
use phantom_core::world::row_change_path::{
    ROW_CHANGE_EXIT_M, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M, ROW_CHANGE_START_M,
};
use phantom_core::world::{
    row_change_path, Field, FieldSettings, Footprint, GoalRegion, LidarEmulator, LidarSettings,
    Pose2, RowChangePath,
};
use phantom_core::SettingsError;
use phantom_policy::{CommandPath, GridGeometry, ObservationBuilder, Task};
use rand::RngExt;
use rand_pcg::Pcg64;

/// Policy period, s (10 Hz).
pub const CONTROL_DT_S: f64 = 0.1;
/// Twin integration step, s.
pub const TWIN_DT_S: f64 = 0.02;
/// Waypoint reached within this, m.
pub const WAYPOINT_TOLERANCE_M: f64 = 0.3;
/// Time to reach one waypoint, s.
pub const WAYPOINT_DEADLINE_S: f64 = 8.0;
/// Waypoint episode length (success when reached), s.
pub const WAYPOINT_EPISODE_S: f64 = 20.0;
/// Row change: an episode ends (as a time-out) when the robot is this far from its route, m.
pub const ROW_CHANGE_STRAY_M: f64 = 1.0;
/// Row change: time limit of the full maneuver, s (an episode spawned at progress u along
/// the maneuver gets this × max(1 − u, 0.3)).
pub const ROW_CHANGE_TIME_LIMIT_S: f64 = 25.0;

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

/// Length of [`Env::critic_extras`].
pub const CRITIC_EXTRAS: usize = 5;

/// Result of one step.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepOut {
    /// Reward.
    pub reward: f32,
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
    /// The twin the episodes randomise (see [`Env::set_twin_params`]).
    twin_params: TwinParams,
    twin: Twin,
    t_s: f64,
    /// Waypoint task.
    route: Route,
    since_waypoint_s: f64,
    /// Grid tasks.
    field: Option<Field>,
    goal: GoalRegion,
    /// Row change: the route the `row_change` node would build (observation `waypoint[2]`).
    row_change_route: RowChangeRoute,
    /// The nodes' command path: the observation (grid, route waypoint, last command) and the
    /// safety filter between the policy and the twin (see [`node_safety_settings`]); reset
    /// with each episode.
    path: CommandPath,
    time_limit_s: f64,
    lidar: LidarEmulator,
    grid: GridBuilder,
    footprint: Footprint,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
    /// Dense row-change penalty weight w_a.
    pub w_a: f32,
    /// Row change: reward for each waypoint of the route reached before the goal (eq. (4)'s
    /// r^g on the maneuver's route; 0 = eq. (6), the goal alone).
    pub route_waypoint_reward: f32,
    /// Obstacles per under-canopy field.
    pub obstacles: u32,
    /// Row length of the grid tasks, m.
    pub row_length_m: f64,
    /// Row change: probability that an episode starts at a uniformly drawn point of the
    /// nominal maneuver instead of its start (0 = always the full maneuver, as `phantom eval`).
    pub spawn_along_path: f64,
    /// Row change: the earliest progress a spawn along the path may start at (the reverse
    /// curriculum of `phantom train stage2 --spawn-curriculum` lowers it from near the goal
    /// to 0 as the policy succeeds).
    pub spawn_progress_min: f64,
    /// Row change: the latest progress a spawn along the path may start at (1 = up to the
    /// neighbour's mouth; the curriculum's window keeps spawns near its frontier).
    pub spawn_progress_max: f64,
}

/// `base` (the default twin, or a calibrated one) with this episode's draw: each parameter
/// that has an `uncertainty` range (what `phantom sysid` could not pin down, or the span of
/// several terrains) uniformly within it, then the wheel slip and constant force on top.
fn randomized_twin(base: &TwinParams, rng: &mut Pcg64) -> Twin {
    let mut p = base.drawn_within_uncertainty(|[lo, hi]| {
        if lo < hi {
            rng.random_range(lo..hi)
        } else {
            lo
        }
    });
    for effect in [EffectName::WheelSlip, EffectName::ExternalForce] {
        if !p.effects.contains(&effect) {
            p.effects.push(effect);
        }
    }
    p.wheel_slip.v_efficiency = rng.random_range(0.85..1.0);
    p.wheel_slip.omega_efficiency = rng.random_range(0.8..1.0);
    p.external_force.force_x_n = rng.random_range(-3.0..3.0);
    p.external_force.force_y_n = rng.random_range(-3.0..3.0);
    Twin::new(&p).unwrap_or_else(|_| {
        Twin::new(base).expect("the base twin params were validated when loaded")
    })
}

impl Env {
    /// A new environment (call [`Env::reset`] before stepping).
    pub fn new(task: Task, grid: &GridSettings, rng: &mut Pcg64) -> Self {
        let lidar = LidarEmulator::new(LidarSettings {
            range_noise_std_m: 0.02,
            dropout_probability: 0.05,
            ..LidarSettings::default()
        })
        .expect("default lidar settings are valid");
        Self {
            task,
            twin: randomized_twin(&TwinParams::default(), rng),
            twin_params: TwinParams::default(),
            t_s: 0.0,
            route: Route::default(),
            since_waypoint_s: 0.0,
            field: None,
            goal: GoalRegion {
                x_m: 0.0,
                y_m: 0.0,
                radius_m: 0.0,
            },
            row_change_route: RowChangeRoute::from_start(
                &RoutePose::default(),
                &RowChangeRouteSettings::default(),
            ),
            path: CommandPath::new(task, &grid_geometry(grid), false, node_safety_settings())
                .expect("the nodes' default safety settings are valid"),
            time_limit_s: 0.0,
            lidar,
            grid: GridBuilder::new(grid.clone()).expect("training grid settings are valid"),
            footprint: Footprint::default(),
            ranges: Vec::new(),
            points: Vec::new(),
            w_a: 0.0,
            route_waypoint_reward: 0.0,
            obstacles: 0,
            row_length_m: 6.0,
            spawn_along_path: 0.0,
            spawn_progress_min: 0.0,
            spawn_progress_max: 1.0,
        }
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
        let left = match self.task {
            Task::Waypoint => 1.0 - self.since_waypoint_s / WAYPOINT_DEADLINE_S,
            _ => 1.0 - self.t_s / self.time_limit_s.max(CONTROL_DT_S),
        };
        let (sin, cos) = s.theta_rad.sin_cos();
        let (dx, dy) = (self.goal.x_m - s.x_m, self.goal.y_m - s.y_m);
        let goal = match self.task {
            Task::Waypoint => [0.0; 2],
            _ => [cos * dx + sin * dy, -sin * dx + cos * dy],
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

    /// Length of the grid part of the observation (0 for the waypoint task).
    pub fn grid_observation_len(&self) -> usize {
        match self.task {
            Task::Waypoint => 0,
            _ => self.grid.grid().observation_len(),
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.path.observation_builder().len()
    }

    /// The twin the next episodes randomise (default: `TwinParams::default()`; a calibrated
    /// one from `--twin`, `crate::twin_file`). Its effects must be valid.
    pub fn set_twin_params(&mut self, params: &TwinParams) {
        self.twin_params = params.clone();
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
        let s = self.twin.state();
        Pose2 {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
        }
    }

    /// Starts a new randomized episode and writes the first observation.
    pub fn reset(&mut self, rng: &mut Pcg64, obs: &mut [f32]) {
        self.twin = randomized_twin(&self.twin_params, rng);
        self.path.reset();
        self.t_s = 0.0;
        self.since_waypoint_s = 0.0;
        match self.task {
            Task::Waypoint => {
                let th = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let start = TwinState {
                    x_m: rng.random_range(-0.5..0.5),
                    y_m: rng.random_range(-0.5..0.5),
                    theta_rad: th,
                    v_m_s: 0.0,
                    omega_rad_s: 0.0,
                };
                self.twin.set_state(start);
                let mut heading = th + rng.random_range(-0.3..0.3);
                let mut p = [start.x_m, start.y_m];
                let n = (WAYPOINT_EPISODE_S / 0.8) as usize + 2;
                let wps = (0..n)
                    .map(|_| {
                        let d = rng.random_range(1.0..2.5);
                        p = [p[0] + d * heading.cos(), p[1] + d * heading.sin()];
                        heading += rng.random_range(-0.8..0.8);
                        p
                    })
                    .collect();
                self.route = Route::new(wps, WAYPOINT_TOLERANCE_M);
            }
            _ => {
                let mut fs = FieldSettings {
                    pose: Pose2 {
                        x_m: rng.random_range(-2.0..2.0),
                        y_m: rng.random_range(-2.0..2.0),
                        theta_rad: rng.random_range(-3.14..3.14),
                    },
                    rows: 4,
                    row_spacing_m: rng.random_range(0.70..0.82),
                    row_length_m: self.row_length_m,
                    row_curvature_per_m: rng.random_range(-0.02..0.02),
                    ..FieldSettings::default()
                };
                fs.obstacles.count = self.obstacles;
                fs.obstacles.diameter_m = [0.05, 0.15];
                fs.obstacles.lateral_offset_m = 0.25;
                let field = Field::generate(&fs, rng).expect("randomized field settings are valid");
                let k = rng.random_range(0..field.corridors() - 1);
                let (spawn, goal, limit, full_row_change) = if self.task == Task::UnderCanopy {
                    let e = field.corridor_entry(k, 0.5);
                    (
                        e,
                        field.end_of_row_goal(k, 0.5, 0.4),
                        (self.row_length_m + 1.0) / 0.3,
                        false,
                    )
                } else {
                    let path = row_change_path(&field, k);
                    let u: f64 = if rng.random_range(0.0..1.0) < self.spawn_along_path {
                        let lo = self.spawn_progress_min.clamp(0.0, 0.99);
                        rng.random_range(lo..self.spawn_progress_max.clamp(lo + 0.01, 1.0))
                    } else {
                        0.0
                    };
                    let g = field
                        .next_row_goal(k, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
                        .expect("k + 1 is a corridor");
                    // The time limit shrinks with the part of the maneuver left, to half of
                    // it at the goal. It once shrank to 30 %: a spawn at progress 0.6 then had
                    // 10 s for 1.9 m, and a privileged path follower at the experts' turn
                    // speed (0.25 m/s) timed out in 18 % of them (`--example
                    // row_change_feasibility`), a ceiling the curriculum could not pass.
                    let limit = ROW_CHANGE_TIME_LIMIT_S * (1.0 - 0.5 * u);
                    (path.at(u), g, limit, u == 0.0)
                };
                // A full row change starts where the under-canopy policy hands over, on the
                // row's centre line and aligned with it (±5 cm, ±0.05 rad): its route is
                // built from that pose, and a start turned by 0.15 rad would swing the half
                // circle 0.25 m sideways, as far as the row end. A spawn along the path keeps
                // the wider spread, so the policy learns to correct its pose.
                let (lat_max, yaw_max) = if full_row_change {
                    (0.05, 0.05)
                } else {
                    (0.08, 0.15)
                };
                let (sin, cos) = spawn.theta_rad.sin_cos();
                let lat = rng.random_range(-lat_max..lat_max);
                self.twin.set_state(TwinState {
                    x_m: spawn.x_m - sin * lat,
                    y_m: spawn.y_m + cos * lat,
                    theta_rad: spawn.theta_rad + rng.random_range(-yaw_max..yaw_max),
                    v_m_s: 0.0,
                    omega_rad_s: 0.0,
                });
                if self.task == Task::RowChange {
                    let pose = self.pose();
                    self.row_change_route = randomized_row_change_route(
                        &row_change_path(&field, k),
                        pose,
                        full_row_change,
                        fs.row_spacing_m,
                        rng,
                    );
                    // A spawn along the path starts with the waypoints behind it passed.
                    self.row_change_route.update(&route_pose(pose));
                }
                self.field = Some(field);
                self.goal = goal;
                self.time_limit_s = limit;
            }
        }
        self.observe(rng, obs);
    }

    fn observe(&mut self, rng: &mut Pcg64, obs: &mut [f32]) {
        let pose = self.pose();
        match self.task {
            Task::Waypoint => {
                let p = RoutePose {
                    x_m: pose.x_m,
                    y_m: pose.y_m,
                    yaw_rad: pose.theta_rad,
                };
                let o = self.route.observation(&p).unwrap_or([0.0; 2]);
                self.path.observation_mut().set_waypoint(o);
            }
            _ => {
                let field = self.field.as_ref().expect("reset first");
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
                if self.task == Task::RowChange {
                    let w = self.row_change_route.observation(&route_pose(pose));
                    self.path.observation_mut().set_waypoint(w);
                }
            }
        }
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
        let substeps = (CONTROL_DT_S / TWIN_DT_S).round() as usize;
        let mut collided = false;
        for _ in 0..substeps {
            self.twin.step(cmd, TWIN_DT_S);
            if let Some(f) = &self.field {
                if self.task != Task::Waypoint && self.footprint.collides(f.index(), &self.pose()) {
                    collided = true;
                    break;
                }
            }
        }
        // Impulse torques: a sudden yaw-rate kick now and then.
        if rng.random_range(0.0..1.0) < 0.01 {
            let mut s = *self.twin.state();
            s.omega_rad_s += rng.random_range(-0.5..0.5);
            self.twin.set_state(s);
        }
        self.t_s += CONTROL_DT_S;
        self.since_waypoint_s += CONTROL_DT_S;
        let pose = self.pose();
        let mut route_waypoints_reached = 0;
        if self.task == Task::RowChange {
            let before = self.row_change_route.next_index();
            self.row_change_route.update(&route_pose(pose));
            route_waypoints_reached = self.row_change_route.next_index() - before;
        }
        let mut out = StepOut {
            commanded: [cmd.v_m_s as f32, cmd.omega_rad_s as f32],
            ..StepOut::default()
        };
        match self.task {
            Task::Waypoint => {
                let before = self.route.next_index();
                self.route.update(&RoutePose {
                    x_m: pose.x_m,
                    y_m: pose.y_m,
                    yaw_rad: pose.theta_rad,
                });
                let reached = self.route.next_index() - before;
                if reached > 0 {
                    out.reward += reached as f32;
                    self.since_waypoint_s = 0.0;
                }
                if self.since_waypoint_s > WAYPOINT_DEADLINE_S {
                    out.reward -= 1.0;
                    out.done = true;
                    out.timed_out = true;
                } else if self.t_s >= WAYPOINT_EPISODE_S - 1e-9 {
                    out.done = true;
                    out.success = true;
                }
            }
            _ => {
                if self.task == Task::RowChange {
                    if action[0] < 0.0 {
                        out.reward -= self.w_a;
                    }
                    out.reward += self.route_waypoint_reward * route_waypoints_reached as f32;
                }
                if collided {
                    out.reward -= 1.0;
                    out.done = true;
                    out.collided = true;
                } else if self.goal.contains(pose.x_m, pose.y_m) {
                    out.reward += 1.0;
                    out.done = true;
                    out.success = true;
                } else if self.t_s >= self.time_limit_s || self.strayed(pose) {
                    out.reward -= 1.0;
                    out.done = true;
                    out.timed_out = true;
                }
            }
        }
        if out.done {
            self.reset(rng, obs);
        } else {
            self.observe(rng, obs);
        }
        out
    }
}

/// The row-change expert set up for this task's maneuver in `field` (the nominal
/// [`row_change_path`]: its exit leg from the spawn, [`ROW_CHANGE_START_M`] before the row
/// end, and its entry leg up to the goal).
pub fn row_change_expert(field: &Field) -> Result<RowChange, SettingsError> {
    RowChange::new(RowChangeSettings {
        row_spacing_m: field.settings().row_spacing_m,
        exit_distance_m: ROW_CHANGE_START_M + ROW_CHANGE_EXIT_M,
        enter_distance_m: ROW_CHANGE_EXIT_M + ROW_CHANGE_GOAL_INSIDE_M,
        ..RowChangeSettings::default()
    })
}

impl Env {
    /// Row change: the robot is more than [`ROW_CHANGE_STRAY_M`] from its route. It ends the
    /// episode as the time-out it would come to: with the time-out 25 s away, and discounted
    /// by γ^250 ≈ 0.08, driving out of the field into open ground was the policy's way to
    /// avoid the early −1 of a collision (measured: 85 % time-outs, the greedy policy driving
    /// straight out of the headland).
    fn strayed(&self, pose: Pose2) -> bool {
        self.task == Task::RowChange
            && self.row_change_route.distance_m([pose.x_m, pose.y_m]) > ROW_CHANGE_STRAY_M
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
fn route_pose(p: Pose2) -> RoutePose {
    RoutePose {
        x_m: p.x_m,
        y_m: p.y_m,
        yaw_rad: p.theta_rad,
    }
}

/// The route of one row-change episode, as the `row_change` node would build it: from the
/// odometry pose where the maneuver starts, with the errors the field adds. For a full
/// maneuver the start is the spawn itself; for a spawn along the path it is the nominal start
/// with a full maneuver's placement noise (±5 cm, ±0.05 rad). On top: a start up to ±0.15 m
/// early or late along the row and a `row_spacing_m` parameter off by up to ±0.03 m.
fn randomized_row_change_route(
    path: &RowChangePath,
    spawn: Pose2,
    full_row_change: bool,
    row_spacing_m: f64,
    rng: &mut Pcg64,
) -> RowChangeRoute {
    let nominal = path.at(0.0);
    let start = if full_row_change {
        spawn
    } else {
        let (sin, cos) = nominal.theta_rad.sin_cos();
        let lat = rng.random_range(-0.05..0.05);
        Pose2 {
            x_m: nominal.x_m - sin * lat,
            y_m: nominal.y_m + cos * lat,
            theta_rad: nominal.theta_rad + rng.random_range(-0.05..0.05),
        }
    };
    let settings = RowChangeRouteSettings {
        row_spacing_m: row_spacing_m + rng.random_range(-0.03..0.03),
        row_end_ahead_m: ROW_CHANGE_START_M + rng.random_range(-0.15..0.15),
        exit_past_end_m: ROW_CHANGE_EXIT_M,
        goal_inside_m: ROW_CHANGE_GOAL_INSIDE_M,
        ..RowChangeRouteSettings::default()
    };
    RowChangeRoute::from_start(&route_pose(start), &settings)
}

/// Several environments stepped in order with one RNG stream each.
#[derive(Debug)]
pub struct VecEnv {
    /// The environments.
    pub envs: Vec<Env>,
    rngs: Vec<Pcg64>,
    /// Current observations `[n, obs_dim]`.
    pub obs: Vec<f32>,
    /// Observation length.
    pub obs_dim: usize,
}

impl VecEnv {
    /// `n` environments of `task`, seeded from `seed`.
    pub fn new(task: Task, n: usize, seed: u64, configure: impl Fn(&mut Env)) -> Self {
        use rand::SeedableRng;
        let grid = training_grid();
        let mut rngs: Vec<Pcg64> = (0..n)
            .map(|i| Pcg64::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(i as u64)))
            .collect();
        let mut envs: Vec<Env> = rngs.iter_mut().map(|r| Env::new(task, &grid, r)).collect();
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
        }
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
        let d = self.obs_dim;
        (0..self.envs.len())
            .map(|i| {
                self.envs[i].step(
                    actions[i],
                    &mut self.rngs[i],
                    &mut self.obs[i * d..(i + 1) * d],
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_core::expert::{RobotState, RowChangePhase};
    use rand::SeedableRng;

    fn row_change_env(seed: u64) -> (Env, Pcg64, Vec<f32>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut env = Env::new(Task::RowChange, &training_grid(), &mut rng);
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut rng, &mut obs);
        (env, rng, obs)
    }

    #[test]
    fn the_row_change_drives_the_twin_through_the_nodes_rate_limits() {
        let (mut env, mut rng, mut obs) = row_change_env(77);
        // From rest, full speed asked: one 0.1 s step moves at most 1.5 m/s² × 0.1 s.
        let out = env.step([1.2, 6.0], &mut rng, &mut obs);
        assert!(!out.done);
        let s = env.twin_state();
        assert!(s.v_m_s <= 0.15 + 1e-6, "v {}", s.v_m_s);
        assert!(
            s.omega_rad_s.abs() <= 0.8 + 0.5 + 1e-6,
            "ω {}",
            s.omega_rad_s
        );
        // What a conditioned decoder is fed back is the limited command, as in the node: one
        // rate-limited step up from the previous one.
        let next = env.step([1.2, 6.0], &mut rng, &mut obs);
        let dv = next.commanded[0] - out.commanded[0];
        let dw = next.commanded[1] - out.commanded[1];
        assert!(
            (dv - 0.15).abs() < 1e-5,
            "{:?} → {:?}",
            out.commanded,
            next.commanded
        );
        assert!(
            (dw - 0.8).abs() < 1e-5,
            "{:?} → {:?}",
            out.commanded,
            next.commanded
        );
        // Every task drives through the same filter: the under-canopy one too.
        let mut rng = Pcg64::seed_from_u64(77);
        let mut uc = Env::new(Task::UnderCanopy, &training_grid(), &mut rng);
        let mut obs = vec![0.0; uc.obs_dim()];
        uc.reset(&mut rng, &mut obs);
        let first = uc.step([1.2, 6.0], &mut rng, &mut obs);
        let second = uc.step([1.2, 6.0], &mut rng, &mut obs);
        let dv = second.commanded[0] - first.commanded[0];
        assert!((dv - 0.15).abs() < 1e-5, "{first:?} → {second:?}");
    }

    #[test]
    fn episodes_drive_the_twin_they_are_given() {
        // The same spawn and commands in the default twin (ω gain 0.7) and a calibrated one
        // (0.35): the calibrated robot turns about half as far.
        let turned = |gain: Option<f64>| {
            let mut rng = Pcg64::seed_from_u64(5);
            let mut env = Env::new(Task::Waypoint, &training_grid(), &mut rng);
            if let Some(g) = gain {
                let mut p = TwinParams::default();
                p.omega_gain.gain = g;
                env.set_twin_params(&p);
            }
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset(&mut rng, &mut obs);
            let th0 = env.twin_state().theta_rad;
            for _ in 0..10 {
                env.step([0.0, 1.0], &mut rng, &mut obs);
            }
            env.twin_state().theta_rad - th0
        };
        let (default, calibrated) = (turned(None), turned(Some(0.35)));
        let ratio = calibrated / default;
        assert!((0.4..0.6).contains(&ratio), "{default} vs {calibrated}");
    }

    #[test]
    fn episodes_draw_the_identified_parameters_within_their_intervals() {
        // A calibrated twin whose yaw gain sysid bounds to [0.2, 0.7]: each episode draws its
        // own, so the same commands turn the robot by amounts spanning that range.
        let mut p = TwinParams::default();
        p.omega_gain.gain = 0.45;
        p.uncertainty
            .insert(EffectName::OmegaGain, "gain", [0.2, 0.7]);
        p.validate().expect("valid");
        let mut rng = Pcg64::seed_from_u64(8);
        let mut env = Env::new(Task::Waypoint, &training_grid(), &mut rng);
        env.set_twin_params(&p);
        let mut obs = vec![0.0; env.obs_dim()];
        let turns: Vec<f64> = (0..16)
            .map(|_| {
                env.reset(&mut rng, &mut obs);
                let th0 = env.twin_state().theta_rad;
                for _ in 0..5 {
                    env.step([0.0, 1.0], &mut rng, &mut obs);
                }
                env.twin_state().theta_rad - th0
            })
            .collect();
        let (lo, hi) = turns
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(*t), b.max(*t)));
        assert!(hi > 1.8 * lo, "turns {turns:?}");
    }

    #[test]
    fn the_row_change_observation_ends_with_the_routes_next_waypoint() {
        for seed in 0..20 {
            let (mut env, mut rng, mut obs) = row_change_env(300 + seed);
            let n = env.grid.grid().observation_len();
            assert_eq!(obs.len(), n + 2);
            // A full maneuver: the exit point 1.5 m (± the start's 0.15 m) straight ahead.
            let w = [obs[n], obs[n + 1]];
            assert!((1.3..=1.7).contains(&w[0]) && w[1].abs() < 0.12, "{w:?}");
            // The row-change expert's run ends with the route at its goal.
            let mut expert =
                row_change_expert(env.field.as_ref().expect("grid task")).expect("valid settings");
            for i in 0..300u64 {
                let out = expert.step(&RobotState::from(env.twin_state()), i * 100_000_000);
                let last = env.row_change_route.clone();
                if env
                    .step(
                        [out.v_m_s as f32, out.omega_rad_s as f32],
                        &mut rng,
                        &mut obs,
                    )
                    .done
                {
                    assert_eq!(last.next_index(), last.waypoints().len() - 1, "seed {seed}");
                    break;
                }
            }
        }
    }

    #[test]
    fn row_change_path_runs_from_the_row_into_the_neighbours_mouth() {
        let (env, ..) = row_change_env(1);
        let field = env.field.as_ref().expect("grid task");
        let path = row_change_path(field, 0);
        let s = field.settings();
        let start = path.at(0.0);
        let (x0, y0) = field.corridor_point(0, s.row_length_m - ROW_CHANGE_START_M);
        assert!((start.x_m - x0).hypot(start.y_m - y0) < 1e-9);
        let end = path.at(1.0);
        let (x1, y1) = field.corridor_point(1, s.row_length_m);
        assert!((end.x_m - x1).hypot(end.y_m - y1) < 1e-9);
        let turned = end.theta_rad - s.pose.theta_rad;
        assert!((turned - std::f64::consts::PI).abs() < 1e-9);
        // Continuous: samples 1/400 of the length apart are at most that far apart (+1% for
        // the bent first leg, counted along x).
        let step = path.length_m() / 400.0;
        for i in 0..400 {
            let (a, b) = (path.at(i as f64 / 400.0), path.at((i + 1) as f64 / 400.0));
            assert!((a.x_m - b.x_m).hypot(a.y_m - b.y_m) <= 1.01 * step);
        }
        // The goal lies ROW_CHANGE_GOAL_INSIDE_M beyond the path's end.
        let g = field
            .next_row_goal(0, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
            .expect("corridor 1");
        let d = (g.x_m - end.x_m).hypot(g.y_m - end.y_m);
        assert!((d - ROW_CHANGE_GOAL_INSIDE_M).abs() < 0.05, "{d}");
    }

    #[test]
    fn row_change_path_is_collision_free_and_outside_the_goal() {
        for seed in 0..20 {
            let (env, ..) = row_change_env(seed);
            let field = env.field.as_ref().expect("grid task");
            for k in 0..field.corridors() - 1 {
                let path = row_change_path(field, k);
                let g = field
                    .next_row_goal(k, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
                    .expect("k + 1");
                for i in 0..=200 {
                    let p = path.at(i as f64 / 200.0);
                    assert!(
                        !env.footprint.collides(field.index(), &p),
                        "seed {seed} k {k} u {i}"
                    );
                    assert!(!g.contains(p.x_m, p.y_m));
                }
            }
        }
    }

    /// The task is solvable by the expert that made the Stage I row-change demonstrations,
    /// with the twin's domain randomization, from the maneuver's start.
    #[test]
    fn the_row_change_expert_solves_the_row_change_task() {
        let (mut succ, mut collided, n) = (0, 0, 40);
        for seed in 0..n {
            let (mut env, mut rng, mut obs) = row_change_env(100 + seed);
            let mut expert =
                row_change_expert(env.field.as_ref().expect("grid task")).expect("valid settings");
            for i in 0..(ROW_CHANGE_TIME_LIMIT_S / CONTROL_DT_S) as u64 + 1 {
                let out = expert.step(&RobotState::from(env.twin.state()), i * 100_000_000);
                let r = env.step(
                    [out.v_m_s as f32, out.omega_rad_s as f32],
                    &mut rng,
                    &mut obs,
                );
                if r.done {
                    succ += usize::from(r.success);
                    collided += usize::from(!r.success && r.reward < 0.0);
                    break;
                }
                assert_ne!(expert.phase(), RowChangePhase::TimedOut);
            }
        }
        // The spawn's ±0.15 rad heading error tilts the expert's row frame (fixed at its
        // first step), so a few episodes may clip a stem.
        assert!(
            succ * 10 >= n as usize * 9,
            "{succ}/{n} ({collided} collisions)"
        );
    }

    #[test]
    fn a_time_out_is_penalised_as_a_collision() {
        for (task, want) in [(Task::RowChange, -1.0), (Task::UnderCanopy, -1.0)] {
            let mut rng = Pcg64::seed_from_u64(7);
            let mut env = Env::new(task, &training_grid(), &mut rng);
            let mut obs = vec![0.0; env.obs_dim()];
            env.reset(&mut rng, &mut obs);
            // Standing still, without the external-force DR (it would push the robot into a
            // row), in the open: the headland (row change) or before the rows (under-canopy).
            let field = env.field.clone().expect("grid task");
            let at = match task {
                Task::RowChange => row_change_path(&field, 0).at(0.6),
                _ => field.corridor_entry(0, 0.5),
            };
            env.twin = Twin::new(&TwinParams::default()).expect("default twin");
            env.twin.set_state(TwinState {
                x_m: at.x_m,
                y_m: at.y_m,
                theta_rad: at.theta_rad,
                v_m_s: 0.0,
                omega_rad_s: 0.0,
            });
            let last = loop {
                let r = env.step([0.0, 0.0], &mut rng, &mut obs);
                if r.done {
                    break r;
                }
            };
            assert!(!last.success);
            assert!(last.timed_out && !last.collided, "{task:?}");
            assert_eq!(last.reward, want, "{task:?}");
        }
    }

    #[test]
    fn spawns_along_the_path_cover_the_maneuver_and_eval_starts_at_its_start() {
        let mut rng = Pcg64::seed_from_u64(3);
        let mut env = Env::new(Task::RowChange, &training_grid(), &mut rng);
        let mut obs = vec![0.0; env.obs_dim()];
        let heading_change = |env: &Env| {
            let f = env.field.as_ref().expect("grid task");
            (env.twin.state().theta_rad - f.settings().pose.theta_rad).abs()
        };
        // At the start: the rows' heading (≤ atan(0.02 · 5 m) at the start) ± 0.15 rad.
        for _ in 0..20 {
            env.reset(&mut rng, &mut obs);
            assert!(heading_change(&env) <= 0.1f64.atan() + 0.15 + 1e-9);
        }
        env.spawn_along_path = 1.0;
        let turned = (0..50)
            .filter(|_| {
                env.reset(&mut rng, &mut obs);
                heading_change(&env) > 1.0
            })
            .count();
        assert!((10..50).contains(&turned), "{turned}");
    }

    #[test]
    fn critic_extras_count_down_the_time_and_see_the_goal_in_the_robot_frame() {
        let (mut env, mut rng, mut obs) = row_change_env(9);
        let mut ext = [0.0f32; CRITIC_EXTRAS];
        env.critic_extras(&mut ext);
        assert!((ext[0] - 1.0).abs() < 1e-6, "{ext:?}");
        // At the start the goal (the neighbour corridor on the left, back down the rows) lies
        // to the robot's left.
        assert!(ext[4] > 0.3, "{ext:?}");
        env.step([0.3, 0.0], &mut rng, &mut obs);
        let mut after = [0.0f32; CRITIC_EXTRAS];
        env.critic_extras(&mut after);
        assert!(after[0] < ext[0] && after[1] > 0.0, "{after:?}");
    }

    #[test]
    fn the_curriculum_floor_keeps_spawns_past_it() {
        // Progress ≥ 0.9 is past the half circle (it ends at u ≈ 0.84 for any spacing): every
        // spawn faces back along the rows (|Δθ| ≈ π ± 0.15).
        let mut rng = Pcg64::seed_from_u64(4);
        let mut env = Env::new(Task::RowChange, &training_grid(), &mut rng);
        let mut obs = vec![0.0; env.obs_dim()];
        (env.spawn_along_path, env.spawn_progress_min) = (1.0, 0.9);
        env.spawn_progress_max = 0.95;
        for _ in 0..30 {
            env.reset(&mut rng, &mut obs);
            let f = env.field.as_ref().expect("grid task");
            let d = env.twin.state().theta_rad - f.settings().pose.theta_rad;
            assert!(d.cos() < (std::f64::consts::PI - 0.2).cos(), "Δθ {d}");
        }
    }
}
