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
//! - **row_change**, eq. (6): R = w_a r^a + w_g r^g + w_c r^c. Spawn near a corridor's end,
//!   goal inside the neighbour corridor on the left (`Field::next_row_goal`), r^a the dense
//!   penalty on reversing (w_a, 0 by default).
//!
//! Twin DR per episode (as Stage I): wheel-slip efficiencies, a constant external force, and
//! random yaw-rate impulses.
use phantom_core::grid::{GridBuilder, GridSettings, Levelling};
use phantom_core::route::{Pose2 as RoutePose, Route};
use phantom_core::twin::{EffectName, Twin, TwinInput, TwinParams, TwinState};
use phantom_core::world::{
    Field, FieldSettings, Footprint, GoalRegion, LidarEmulator, LidarSettings, Pose2,
};
use phantom_policy::{GridGeometry, Task};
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

/// Result of one step.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepOut {
    /// Reward.
    pub reward: f32,
    /// Episode over (terminal).
    pub done: bool,
    /// Episode over and succeeded.
    pub success: bool,
}

/// One robot in one task.
#[derive(Debug)]
pub struct Env {
    task: Task,
    twin: Twin,
    t_s: f64,
    /// Waypoint task.
    route: Route,
    since_waypoint_s: f64,
    /// Grid tasks.
    field: Option<Field>,
    goal: GoalRegion,
    time_limit_s: f64,
    lidar: LidarEmulator,
    grid: GridBuilder,
    footprint: Footprint,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
    /// Dense row-change penalty weight w_a.
    pub w_a: f32,
    /// Obstacles per under-canopy field.
    pub obstacles: u32,
    /// Row length of the grid tasks, m.
    pub row_length_m: f64,
}

fn randomized_twin(rng: &mut Pcg64) -> Twin {
    let mut p = TwinParams::default();
    p.effects.push(EffectName::WheelSlip);
    p.effects.push(EffectName::ExternalForce);
    p.wheel_slip.v_efficiency = rng.random_range(0.85..1.0);
    p.wheel_slip.omega_efficiency = rng.random_range(0.8..1.0);
    p.external_force.force_x_n = rng.random_range(-3.0..3.0);
    p.external_force.force_y_n = rng.random_range(-3.0..3.0);
    Twin::new(&p).unwrap_or_else(|_| {
        Twin::new(&TwinParams::default()).expect("default twin params are valid")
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
            twin: randomized_twin(rng),
            t_s: 0.0,
            route: Route::default(),
            since_waypoint_s: 0.0,
            field: None,
            goal: GoalRegion {
                x_m: 0.0,
                y_m: 0.0,
                radius_m: 0.0,
            },
            time_limit_s: 0.0,
            lidar,
            grid: GridBuilder::new(grid.clone()).expect("training grid settings are valid"),
            footprint: Footprint::default(),
            ranges: Vec::new(),
            points: Vec::new(),
            w_a: 0.0,
            obstacles: 0,
            row_length_m: 6.0,
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        match self.task {
            Task::Waypoint => 2,
            _ => self.grid.grid().observation_len(),
        }
    }

    fn pose(&self) -> Pose2 {
        let s = self.twin.state();
        Pose2 {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
        }
    }

    /// Starts a new randomized episode and writes the first observation.
    pub fn reset(&mut self, rng: &mut Pcg64, obs: &mut [f32]) {
        self.twin = randomized_twin(rng);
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
                let (spawn, goal, limit) = if self.task == Task::UnderCanopy {
                    let e = field.corridor_entry(k, 0.5);
                    (
                        e,
                        field.end_of_row_goal(k, 0.5, 0.4),
                        (self.row_length_m + 1.0) / 0.3,
                    )
                } else {
                    let (x, y) = field.corridor_point(k, self.row_length_m - 1.0);
                    let e = Pose2 {
                        x_m: x,
                        y_m: y,
                        theta_rad: fs.pose.theta_rad,
                    };
                    let g = field
                        .next_row_goal(k, true, 1.0, 0.4)
                        .expect("k + 1 is a corridor");
                    (e, g, 25.0)
                };
                let (sin, cos) = spawn.theta_rad.sin_cos();
                let lat = rng.random_range(-0.08..0.08);
                self.twin.set_state(TwinState {
                    x_m: spawn.x_m - sin * lat,
                    y_m: spawn.y_m + cos * lat,
                    theta_rad: spawn.theta_rad + rng.random_range(-0.15..0.15),
                    v_m_s: 0.0,
                    omega_rad_s: 0.0,
                });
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
                obs[..2].copy_from_slice(&o);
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
                g.write_observation(obs).expect("obs has the grid's length");
            }
        }
    }

    /// Applies (v [m/s], ω [rad/s]) for one control period and writes the next observation
    /// (of the new episode when this one ended).
    pub fn step(&mut self, action: [f32; 2], rng: &mut Pcg64, obs: &mut [f32]) -> StepOut {
        let cmd = TwinInput {
            v_m_s: f64::from(action[0]),
            omega_rad_s: f64::from(action[1]),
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
        let mut out = StepOut::default();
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
                } else if self.t_s >= WAYPOINT_EPISODE_S - 1e-9 {
                    out.done = true;
                    out.success = true;
                }
            }
            _ => {
                if self.task == Task::RowChange && action[0] < 0.0 {
                    out.reward -= self.w_a;
                }
                if collided {
                    out.reward -= 1.0;
                    out.done = true;
                } else if self.goal.contains(pose.x_m, pose.y_m) {
                    out.reward += 1.0;
                    out.done = true;
                    out.success = true;
                } else if self.t_s >= self.time_limit_s {
                    out.reward -= 1.0;
                    out.done = true;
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
