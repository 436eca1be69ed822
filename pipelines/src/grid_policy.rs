//! Grid → encoder → frozen decoder → safety: the under-canopy and row-change pipeline.
//!
//! A cloud builds the occupancy grid as it arrives (levelled by the latest IMU orientation) and
//! writes the policy observation; each control tick runs the policy on the latest observation
//! (plus the last command for a conditioned decoder) and passes its (v, ω) through the safety
//! filter, which zeroes it when the cloud or IMU is stale. A cloud with a bad layout is reported
//! and dropped; the previous grid stays, and ages out through the safety filter.
//!
//! The row change also feeds the policy the next waypoint of its route
//! (`phantom_core::row_change_route`): the first odometry pose after start-up is the
//! maneuver's start and fixes the route; each pose advances it, and each tick the next
//! waypoint is expressed in the latest pose. Until a pose has arrived the row change commands
//! zero, and it requires odometry in the safety filter (stale odometry is a stale waypoint).
//! A right row change (`row_change.direction: right`) runs the left-trained policy mirrored
//! (`phantom_policy::mirror`): the grid must then be centred on the robot's x axis.
use phantom_core::grid::{GridBuilder, GridError, GridSettings, Levelling};
use phantom_core::route::Pose2;
use phantom_core::row_change_route::{RowChangeRoute, RowChangeRouteSettings, TurnDirection};
use phantom_core::safety::{
    SafetyFilter, SafetyInput, SafetySettings, SafetyStatus, VelocityCommand,
};
use phantom_core::SettingsError;
use phantom_msgs::{Imu, OccupancyGrid, Odometry, PointCloud2};
use phantom_policy::{
    CommandPath, GridGeometry, ObservationSpec, Policy, PolicyConfig, PolicyError, PolicyOutput,
    RouteSource, Task, Variant,
};

/// Settings of the grid-policy pipeline.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPolicySettings {
    /// Occupancy grid.
    pub grid: GridSettings,
    /// Safety filter.
    pub safety: SafetySettings,
    /// Latent variant the node expects of its models (`lpc`, `vq-lpc`, `direct`).
    pub variant: String,
    /// Whether the decoder takes the last action.
    pub conditioned: bool,
    /// Row change: its route from the start pose (ignored by `under_canopy`).
    pub row_change: RowChangeRouteSettings,
}

impl Default for GridPolicySettings {
    fn default() -> Self {
        Self {
            grid: GridSettings::default(),
            safety: SafetySettings::default(),
            variant: "lpc".into(),
            conditioned: false,
            row_change: RowChangeRouteSettings::default(),
        }
    }
}

impl GridPolicySettings {
    /// The safety settings the pipeline runs `task` with: the configured ones, with the
    /// inputs the task requires whatever they say (`TaskSpec::required_inputs`: the row
    /// change's odometry, as its route's waypoint is only as fresh as the pose it is
    /// expressed in). `phantom doctor` checks the inputs against these.
    pub fn safety_for(&self, task: Task) -> SafetySettings {
        let mut safety = self.safety.clone();
        for input in task.spec().required_inputs {
            if !safety.required_inputs.contains(input) {
                safety.required_inputs.push(*input);
            }
        }
        safety
    }

    /// The grid's geometry as a model contract states it.
    pub fn grid_geometry(&self) -> GridGeometry {
        let g = &self.grid;
        GridGeometry {
            resolution_m: g.resolution_m as f32,
            cells_x: g.cells_x,
            cells_y: g.cells_y,
            channels: u32::try_from(g.height_bands_m.len()).unwrap_or(u32::MAX),
        }
    }

    /// The model contract this configuration implies, for `task`.
    pub fn policy_config(&self, task: Task) -> Result<PolicyConfig, SettingsError> {
        let variant = match self.variant.as_str() {
            "lpc" => Variant::Lpc,
            "vq-lpc" => Variant::VqLpc,
            "direct" => Variant::Direct,
            other => {
                return Err(SettingsError::new(
                    "variant",
                    format!("`{other}` is not lpc, vq-lpc or direct"),
                ))
            }
        };
        let g = &self.grid;
        let grid = self.grid_geometry();
        let obs = ObservationSpec::new(task, &grid, self.conditioned);
        Ok(PolicyConfig {
            task,
            variant,
            conditioned: self.conditioned,
            obs_dim: obs.len,
            obs_layout: obs.layout,
            obs_units: obs.units,
            grid: Some(grid),
            grid_frame: Some(phantom_policy::GridFrame {
                origin_x_m: g.origin_x_m,
                origin_y_m: g.origin_y_m,
                height_bands_m: g.height_bands_m.clone(),
            }),
            control_rate_hz: None,
            action_scale: None,
        })
    }
}

/// What went wrong with one input or one tick (the pipeline keeps running).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The cloud could not become a grid (layout, orientation).
    #[error("cloud dropped: {0}")]
    Grid(#[from] GridError),
    /// The policy refused the observation or failed.
    #[error("policy step failed: {0}")]
    Policy(#[from] PolicyError),
    /// A row change's route could not be fixed (the robot stops).
    #[error("row change route refused: {0}")]
    Route(SettingsError),
    /// The waypoint node could not use a route or a goal (it keeps the one it had).
    #[error(transparent)]
    Waypoints(super::waypoint_policy::WaypointError),
    /// The NMPC expert refused a route (it keeps the one it had).
    #[error("waypoints refused: {0}")]
    Reference(#[from] phantom_core::expert::ReferenceError),
}

impl From<super::waypoint_policy::WaypointError> for PipelineError {
    /// A policy failure is the policy's, whichever node it happened in.
    fn from(e: super::waypoint_policy::WaypointError) -> Self {
        match e {
            super::waypoint_policy::WaypointError::Policy(p) => Self::Policy(p),
            other => Self::Waypoints(other),
        }
    }
}

/// The latest message of one input the pipeline took: its header stamp and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InputSeen {
    /// Header stamp, ns (`None` for a message without one).
    pub stamp_ns: Option<u64>,
    /// When it arrived, ns (the node's clock live; the safety filter ages it from here).
    pub recv_ns: u64,
}

/// The latest cloud, IMU and odometry the pipeline took (`None` before the first).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InputsSeen {
    /// The latest cloud that became a grid.
    pub cloud: Option<InputSeen>,
    /// The latest IMU sample that levels the grids.
    pub imu: Option<InputSeen>,
    /// The latest finite odometry pose.
    pub odom: Option<InputSeen>,
    /// How many route messages the pipeline has taken (the waypoint and NMPC nodes; absent
    /// from the grid nodes' statuses). Routes often carry no stamp, so a replay finds a
    /// tick's route by this count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub routes: Option<RoutesTaken>,
}

/// The route messages a pipeline has taken since it was made, per topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RoutesTaken {
    /// nav_msgs/Path routes (`/phantom/waypoints`).
    pub paths: u64,
    /// Single goals (`/goal_pose`).
    pub goals: u64,
}

impl InputsSeen {
    /// The entry of `input`.
    pub fn get(&self, input: SafetyInput) -> Option<InputSeen> {
        match input {
            SafetyInput::Cloud => self.cloud,
            SafetyInput::Imu => self.imu,
            SafetyInput::Odom => self.odom,
        }
    }
}

/// One control tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    /// The command to publish (already safe).
    pub cmd: VelocityCommand,
    /// Why the safety filter changed it, if it did.
    pub status: SafetyStatus,
    /// The policy's output before safety, when it ran.
    pub policy: Option<PolicyOutput>,
    /// Stamp (ns) of the cloud whose grid the policy saw.
    pub grid_stamp_ns: Option<u64>,
    /// Stamp (ns) of the IMU sample that levelled that grid.
    pub grid_imu_stamp_ns: Option<u64>,
    /// The inputs the tick rested on.
    pub inputs: InputsSeen,
}

/// The pipeline state.
#[derive(Debug)]
pub struct GridPolicyPipeline {
    task: Task,
    grid: GridBuilder,
    policy: Policy,
    /// Observation, safety filter and last command: the path training and evaluation share.
    path: CommandPath,
    levelling: Levelling,
    grid_stamp_ns: Option<u64>,
    /// Stamp of the IMU sample behind `levelling`, and of the one that levelled the grid.
    levelling_stamp_ns: Option<u64>,
    grid_imu_stamp_ns: Option<u64>,
    inputs: InputsSeen,
    /// Row change only: its route's settings, the latest pose, and the route once started.
    row_change: Option<RowChangeState>,
}

#[derive(Debug)]
struct RowChangeState {
    settings: RowChangeRouteSettings,
    pose: Option<Pose2>,
    route: Option<RowChangeRoute>,
}

impl GridPolicyPipeline {
    /// Builds the pipeline for `task` around a loaded, contract-checked policy.
    pub fn new(
        settings: &GridPolicySettings,
        task: Task,
        policy: Policy,
    ) -> Result<Self, SettingsError> {
        let grid = GridBuilder::new(settings.grid.clone())?;
        // What the task's route is decides what the pipeline keeps besides the grid.
        let row_change = match task.spec().route {
            RouteSource::None => None,
            RouteSource::RowChange => {
                settings
                    .row_change
                    .validate()
                    .map_err(|e| SettingsError::new(format!("row_change.{}", e.field), e.reason))?;
                Some(RowChangeState {
                    settings: settings.row_change.clone(),
                    pose: None,
                    route: None,
                })
            }
            RouteSource::Topics => {
                return Err(SettingsError::new(
                    "task",
                    format!("{task} takes its routes from topics: the waypoint pipeline's"),
                ))
            }
        };
        let mut path = CommandPath::new(
            task,
            &settings.grid_geometry(),
            settings.conditioned,
            settings.safety_for(task),
        )?;
        if row_change.is_some() {
            path.set_mirrored(mirrored(task, &settings.row_change, &settings.grid)?);
        }
        Ok(Self {
            task,
            path,
            row_change,
            grid,
            policy,
            levelling: Levelling::NONE,
            grid_stamp_ns: None,
            levelling_stamp_ns: None,
            grid_imu_stamp_ns: None,
            inputs: InputsSeen::default(),
        })
    }

    /// The policy's observation as the last tick saw it (grid, route waypoint, last command).
    pub fn observation(&self) -> &[f32] {
        self.path.observation_builder().values()
    }

    /// The latest inputs taken, as the next tick will rest on them.
    pub fn inputs_seen(&self) -> &InputsSeen {
        &self.inputs
    }

    /// Stamp of the IMU sample whose orientation levels the next grid.
    pub fn levelling_stamp_ns(&self) -> Option<u64> {
        self.levelling_stamp_ns
    }

    /// Sets the inputs' receive times to what a recorded tick says the live node had, so the
    /// safety filter ages them as it did live (replay: the recorder received them at other
    /// times than the node).
    pub fn restore_receive_times(&mut self, seen: &InputsSeen) {
        for input in [SafetyInput::Cloud, SafetyInput::Imu, SafetyInput::Odom] {
            if let Some(s) = seen.get(input) {
                self.path.safety_mut().restore_input(input, s.recv_ns);
                let slot = match input {
                    SafetyInput::Cloud => &mut self.inputs.cloud,
                    SafetyInput::Imu => &mut self.inputs.imu,
                    SafetyInput::Odom => &mut self.inputs.odom,
                };
                if let Some(mine) = slot {
                    mine.recv_ns = s.recv_ns;
                }
            }
        }
    }

    /// The control rate the model states, Hz.
    pub fn control_rate_hz(&self) -> f32 {
        self.policy.control_rate_hz()
    }

    /// The latest latent (LPC mean or VQ codeword), for diagnostics.
    pub fn latent(&self) -> &[f32] {
        self.policy.latent()
    }

    /// Input ages for diagnostics.
    pub fn safety(&self) -> &SafetyFilter {
        self.path.safety()
    }

    /// Changes the safety limits while running (the row change keeps requiring odometry).
    pub fn set_safety(
        &mut self,
        settings: &GridPolicySettings,
        task: Task,
    ) -> Result<(), SettingsError> {
        self.path
            .safety_mut()
            .set_settings(settings.safety_for(task))
    }

    /// A cloud arrived at `recv_ns`: build the grid and the observation.
    pub fn on_cloud(&mut self, cloud: &PointCloud2, recv_ns: u64) -> Result<(), PipelineError> {
        let stamp_ns = phantom_core::time::ns_from_time(&cloud.header.stamp).unwrap_or(recv_ns);
        let grid = self
            .grid
            .build_from_cloud(cloud, &self.levelling, stamp_ns)?;
        grid.write_observation(self.path.observation_mut().grid_mut())?;
        self.grid_stamp_ns = Some(stamp_ns);
        self.grid_imu_stamp_ns = self.levelling_stamp_ns;
        self.inputs.cloud = Some(InputSeen {
            stamp_ns: phantom_core::time::ns_from_time(&cloud.header.stamp),
            recv_ns,
        });
        self.path
            .safety_mut()
            .note_input(SafetyInput::Cloud, recv_ns);
        Ok(())
    }

    /// An IMU sample arrived: its orientation levels the next grids.
    pub fn on_imu(&mut self, imu: &Imu, recv_ns: u64) -> Result<(), PipelineError> {
        self.levelling = self.grid.levelling_from_imu(&imu.orientation)?;
        let stamp_ns = phantom_core::time::ns_from_time(&imu.header.stamp);
        self.levelling_stamp_ns = stamp_ns;
        self.inputs.imu = Some(InputSeen { stamp_ns, recv_ns });
        self.path.safety_mut().note_input(SafetyInput::Imu, recv_ns);
        Ok(())
    }

    /// Odometry arrived: the row change's pose (its first one fixes the route, each one
    /// advances it); the safety filter may require it. A pose that is not finite is ignored.
    pub fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        let pose = super::planar_pose(&odom.pose.pose);
        if !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite()) {
            return;
        }
        if let Some(rc) = &mut self.row_change {
            rc.pose = Some(pose);
            rc.route
                .get_or_insert_with(|| RowChangeRoute::from_start(&pose, &rc.settings))
                .update(&pose);
        }
        let stamp_ns = phantom_core::time::ns_from_time(&odom.header.stamp);
        self.inputs.odom = Some(InputSeen { stamp_ns, recv_ns });
        self.path
            .safety_mut()
            .note_input(SafetyInput::Odom, recv_ns);
    }

    /// Row change: fixes the route from `start` with `settings` (replacing the one the first
    /// pose fixed), as the field pipeline does at each row end, and mirrors the policy's view
    /// for a right one. A settings error leaves the route as it was.
    pub fn start_route(
        &mut self,
        start: &Pose2,
        settings: &RowChangeRouteSettings,
        grid: &GridSettings,
    ) -> Result<(), SettingsError> {
        let Some(rc) = &mut self.row_change else {
            return Err(SettingsError::new("task", "only a row change has a route"));
        };
        settings
            .validate()
            .map_err(|e| SettingsError::new(format!("row_change.{}", e.field), e.reason))?;
        let mirror = mirrored(self.task, settings, grid)?;
        rc.settings = settings.clone();
        rc.route = Some(RowChangeRoute::from_start(start, settings));
        self.path.set_mirrored(mirror);
        Ok(())
    }

    /// Continues from `cmd`, what another pipeline sent at `sent_ns` (the field pipeline's
    /// hand-over between its policies): the rate limits ramp from it.
    pub fn continue_from(&mut self, cmd: VelocityCommand, sent_ns: u64) {
        self.path.continue_from(cmd, sent_ns);
    }

    /// A command that is not the policy's (a recovery's back-off, a stop), through this
    /// pipeline's safety filter at `now_ns`, in the robot's frame.
    pub fn scripted(&mut self, cmd: VelocityCommand, now_ns: u64) -> Cycle {
        let mirrored = self.path.is_mirrored();
        let mut proposed = cmd;
        if mirrored {
            // `command` takes the policy's frame.
            proposed.omega_rad_s = -proposed.omega_rad_s;
        }
        let (cmd, status) = self.path.command(Some(proposed), now_ns);
        Cycle {
            cmd,
            status,
            policy: None,
            grid_stamp_ns: self.grid_stamp_ns,
            grid_imu_stamp_ns: self.grid_imu_stamp_ns,
            inputs: self.inputs,
        }
    }

    /// The task it drives.
    pub fn task(&self) -> Task {
        self.task
    }

    /// Whether the policy sees the world mirrored (a right row change).
    pub fn is_mirrored(&self) -> bool {
        self.path.is_mirrored()
    }

    /// The latest grid built.
    pub fn grid(&self) -> Option<&phantom_core::grid::BandGrid> {
        self.grid_stamp_ns.map(|_| self.grid.grid())
    }

    /// Row change: the route, once the first pose has fixed it.
    pub fn row_change_route(&self) -> Option<&RowChangeRoute> {
        self.row_change.as_ref()?.route.as_ref()
    }

    /// Row change: the next waypoint in the robot frame (`None` before the first pose, or
    /// when this is not a row change).
    fn route_observation(&self) -> Option<[f32; 2]> {
        let rc = self.row_change.as_ref()?;
        Some(rc.route.as_ref()?.observation(&rc.pose?))
    }

    /// The latest grid as a debug message.
    pub fn write_grid_msg(&self, msg: &mut OccupancyGrid) -> Result<(), GridError> {
        self.grid
            .grid()
            .write_occupancy_msg(phantom_core::grid::Channel::MaxOverBands, msg)
    }

    /// One control tick at `now_ns`. A policy failure becomes a zero command (and the error).
    pub fn tick(&mut self, now_ns: u64) -> (Cycle, Option<PipelineError>) {
        let hint = self.route_observation();
        let ready = self.grid_stamp_ns.is_some() && (self.row_change.is_none() || hint.is_some());
        if let Some(h) = hint {
            self.path.observation_mut().set_waypoint(h);
        }
        let (tick, error) = self.path.tick(&mut self.policy, ready, now_ns);
        (
            Cycle {
                cmd: tick.cmd,
                status: tick.status,
                policy: tick.policy,
                grid_stamp_ns: self.grid_stamp_ns,
                grid_imu_stamp_ns: self.grid_imu_stamp_ns,
                inputs: self.inputs,
            },
            error.map(PipelineError::Policy),
        )
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.path.stop()
    }
}

impl super::NodePipeline for GridPolicyPipeline {
    const INPUTS: &'static [super::NodeInput] = super::GRID_INPUTS;
    fn needs(&self) -> &'static [super::NodeInput] {
        &[super::NodeInput::Cloud]
    }
    fn on_cloud(&mut self, cloud: &PointCloud2, recv_ns: u64) -> Result<(), PipelineError> {
        Self::on_cloud(self, cloud, recv_ns)
    }
    fn on_imu(&mut self, imu: &Imu, recv_ns: u64) -> Result<(), PipelineError> {
        Self::on_imu(self, imu, recv_ns)
    }
    fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        Self::on_odom(self, odom, recv_ns);
    }
    fn restore_receive_times(&mut self, seen: &InputsSeen) {
        Self::restore_receive_times(self, seen);
    }
    fn write_grid_msg(&self, msg: &mut OccupancyGrid) -> Result<(), GridError> {
        Self::write_grid_msg(self, msg)
    }
    fn control_rate_hz(&self) -> f32 {
        Self::control_rate_hz(self)
    }
    fn latent(&self) -> &[f32] {
        Self::latent(self)
    }
    fn safety(&self) -> &SafetyFilter {
        Self::safety(self)
    }
    fn stop(&mut self) -> VelocityCommand {
        Self::stop(self)
    }
    fn node_tick(&mut self, now_ns: u64) -> super::NodeTick {
        let (cycle, error) = self.tick(now_ns);
        super::NodeTick {
            status: super::status::CycleStatus::of(&cycle, now_ns, None),
            cycle,
            error,
            events: Vec::new(),
        }
    }
}

/// Whether `task` drives the route of `route` mirrored: a right turn of a task trained on left
/// ones (`TaskSpec::mirrored_right`); a task that is not refuses a right turn.
fn mirrored(
    task: Task,
    route: &RowChangeRouteSettings,
    grid: &GridSettings,
) -> Result<bool, SettingsError> {
    if route.direction != TurnDirection::Right {
        return Ok(false);
    }
    if !task.spec().mirrored_right {
        return Err(SettingsError::new(
            "row_change.direction",
            format!("right: {task} has no mirrored policy for right turns"),
        ));
    }
    check_mirrorable(grid)?;
    Ok(true)
}

/// The mirror flips the grid's cell rows: a mirror image only when the grid is centred on the
/// robot's x axis.
fn check_mirrorable(grid: &GridSettings) -> Result<(), SettingsError> {
    let half = 0.5 * grid.resolution_m * f64::from(grid.cells_y);
    if (grid.origin_y_m + half).abs() > 1e-6 {
        return Err(SettingsError::new(
            "grid.origin_y_m",
            format!(
                "{} m: a right row change mirrors the grid, which must be centred on the robot's \
                 x axis (origin_y_m = −{half} m for {} cells of {} m)",
                grid.origin_y_m, grid.cells_y, grid.resolution_m
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
    use phantom_msgs::{Header, Quaternion, Time};
    use phantom_policy::fixtures::{Fixture, FixtureSizes};

    const T0: u64 = 1_700_000_000_000_000_000;

    fn settings(sizes: &FixtureSizes) -> GridPolicySettings {
        let g = sizes.grid;
        let mut s = GridPolicySettings::default();
        s.grid.resolution_m = f64::from(g.resolution_m);
        s.grid.cells_x = g.cells_x;
        s.grid.cells_y = g.cells_y;
        s.grid.origin_x_m = -0.4;
        s.grid.origin_y_m = -0.4;
        s.grid.height_bands_m = vec![[0.05, 0.3], [0.3, 0.8]];
        s
    }

    fn cloud(t_ns: u64) -> PointCloud2 {
        let pts: Vec<LivoxPoint> = (0..40)
            .map(|i| LivoxPoint {
                x: -0.3 + 0.02 * i as f32,
                y: if i % 2 == 0 { 0.3 } else { -0.3 },
                z: 0.2 - 0.45,
                intensity: 10.0,
                tag: 0,
                line: 0,
                timestamp: 0.0,
            })
            .collect();
        let header = Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "livox_frame".into(),
        };
        livox_cloud(header, &pts)
    }

    fn odom(x: f64, y: f64, yaw: f64) -> Odometry {
        let mut o = Odometry::default();
        o.pose.pose.position.x = x;
        o.pose.pose.position.y = y;
        o.pose.pose.orientation = Quaternion::from_yaw(yaw);
        o
    }

    #[test]
    fn the_row_change_sees_its_route_from_the_first_pose_in_the_latest_one() {
        let sizes = FixtureSizes::small();
        let f = Fixture::for_task(Task::ROW_CHANGE, Variant::Lpc, true, &sizes, 5);
        let mut s = settings(&sizes);
        s.conditioned = true;
        s.row_change.row_spacing_m = 0.7;
        let config = s.policy_config(Task::ROW_CHANGE).expect("config");
        assert_eq!(config.obs_layout, "grid[2x8x8],waypoint[2],last_action[2]");
        let policy =
            Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &config).expect("policy");
        let mut p = GridPolicyPipeline::new(&s, Task::ROW_CHANGE, policy).expect("pipeline");
        let c = cloud(T0);
        p.on_cloud(&c, T0).expect("cloud");
        p.on_imu(&Imu::default(), T0).expect("imu");
        // A grid but no pose yet: no route, so no policy step.
        let (cycle, err) = p.tick(T0 + 1);
        assert!(err.is_none() && cycle.policy.is_none(), "{cycle:?}");
        assert_eq!(cycle.cmd, VelocityCommand::ZERO);

        // Start at (1, 2) facing +y: the first waypoint, the exit, is 1.5 m ahead at (1, 3.5);
        // the goal 0.7 m to the left, at (0.3, 2).
        p.on_odom(&odom(1.0, 2.0, std::f64::consts::FRAC_PI_2), T0 + 2);
        let route = p
            .row_change_route()
            .expect("fixed by the first pose")
            .clone();
        let (w0, goal) = (
            route.waypoints()[0],
            *route.waypoints().last().expect("goal"),
        );
        assert!(
            (w0[0] - 1.0).abs() < 1e-9 && (w0[1] - 3.5).abs() < 1e-9,
            "{w0:?}"
        );
        assert!(
            (goal[0] - 0.3).abs() < 1e-9 && (goal[1] - 2.0).abs() < 1e-9,
            "{goal:?}"
        );
        // A later pose moves the robot, not the route (the exit is not reached yet).
        p.on_odom(&odom(0.5, 2.5, std::f64::consts::PI), T0 + 3);
        assert_eq!(
            p.row_change_route().expect("route").waypoints(),
            route.waypoints()
        );
        assert_eq!(p.row_change_route().expect("route").next_index(), 0);
        let (cycle, err) = p.tick(T0 + 4);
        assert!(err.is_none(), "{err:?}");
        let out = cycle.policy.expect("policy ran");

        let mut builder = GridBuilder::new(s.grid.clone()).expect("grid");
        let g = builder
            .build_from_cloud(&c, &Levelling::NONE, T0)
            .expect("grid");
        let mut obs = vec![0.0; config.obs_dim];
        g.write_observation(&mut obs[..sizes.grid.len()])
            .expect("obs");
        // From (0.5, 2.5) facing −x, the exit (1, 3.5) is 0.5 m behind and 1 m to the right.
        let n = sizes.grid.len();
        obs[n] = -0.5;
        obs[n + 1] = -1.0;
        let (want, ..) = f.reference_step(&obs, [0.0; 2]);
        assert!(
            (out.v_m_s - want[0]).abs() < 1e-5 && (out.omega_rad_s - want[1]).abs() < 1e-5,
            "{out:?} vs {want:?}"
        );
    }

    #[test]
    fn the_row_change_stops_when_odometry_goes_stale_and_ignores_a_bad_pose() {
        let sizes = FixtureSizes::small();
        let f = Fixture::for_task(Task::ROW_CHANGE, Variant::VqLpc, false, &sizes, 6);
        let mut s = settings(&sizes);
        s.variant = "vq-lpc".into();
        let config = s.policy_config(Task::ROW_CHANGE).expect("config");
        let policy =
            Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &config).expect("policy");
        let mut p = GridPolicyPipeline::new(&s, Task::ROW_CHANGE, policy).expect("pipeline");
        p.on_odom(&odom(f64::NAN, 0.0, 0.0), T0);
        assert!(p.row_change_route().is_none(), "a NaN pose fixes no route");
        p.on_cloud(&cloud(T0), T0).expect("cloud");
        p.on_imu(&Imu::default(), T0).expect("imu");
        p.on_odom(&odom(0.0, 0.0, 0.0), T0);
        let (cycle, _) = p.tick(T0 + 1_000_000);
        assert!(cycle.policy.is_some());
        // An hour later only the odometry is stale (cloud and IMU are refreshed).
        let later = T0 + 3_600_000_000_000;
        p.on_cloud(&cloud(later), later).expect("cloud");
        p.on_imu(&Imu::default(), later).expect("imu");
        let (cycle, _) = p.tick(later + 1);
        assert_eq!(cycle.cmd, VelocityCommand::ZERO);
        assert!(
            matches!(
                cycle.status,
                SafetyStatus::Zeroed(phantom_core::safety::ZeroReason::Stale {
                    input: SafetyInput::Odom,
                    ..
                })
            ),
            "{:?}",
            cycle.status
        );
    }

    #[test]
    fn a_bad_row_spacing_is_a_settings_error_naming_it() {
        let sizes = FixtureSizes::small();
        let f = Fixture::for_task(Task::ROW_CHANGE, Variant::Lpc, false, &sizes, 7);
        let mut s = settings(&sizes);
        let config = s.policy_config(Task::ROW_CHANGE).expect("config");
        let policy =
            Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &config).expect("policy");
        s.row_change.row_spacing_m = -1.0;
        let e = GridPolicyPipeline::new(&s, Task::ROW_CHANGE, policy).expect_err("refused");
        assert_eq!(e.field, "row_change.row_spacing_m");
    }
}
