//! Odometry + waypoints → encoder → frozen decoder → safety: the waypoint-following pipeline.
//!
//! The observation is the current waypoint in the robot frame (x forward, y left, m), from
//! [`phantom_core::route::Route`] — the same builder the simulator's waypoint task uses — plus
//! the last command for a conditioned decoder. Waypoints arrive as a `nav_msgs/Path` (followed
//! in order) or a single `geometry_msgs/PoseStamped` goal; either replaces the route. Waypoints
//! in the odometry frame (or with an empty frame) are used as they are; waypoints in the robot
//! frame are fixed in the odometry frame at the pose the robot has when they arrive.
use phantom_core::route::{Pose2, Route, RouteState, RouteUpdate};
use phantom_core::safety::{SafetyFilter, SafetyInput, SafetySettings, VelocityCommand};
use phantom_core::SettingsError;
use phantom_msgs::{Odometry, Path, PoseStamped};
use phantom_policy::{CommandPath, GridGeometry, Policy, PolicyConfig, PolicyError, Task, Variant};

use super::grid_policy::{Cycle, InputSeen, InputsSeen, PipelineError, RoutesTaken};
use super::status::CycleStatus;
use super::{NodeInput, NodePipeline, NodeTick};

/// Settings of the waypoint pipeline.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaypointPolicySettings {
    /// Safety filter (requires odometry by default).
    pub safety: SafetySettings,
    /// Latent variant the models must be (`lpc`, `vq-lpc`, `direct`).
    pub variant: String,
    /// Whether the decoder takes the last action.
    pub conditioned: bool,
    /// A waypoint counts as reached within this distance, m.
    pub tolerance_m: f64,
    /// The odometry frame (the waypoints' frame).
    pub odom_frame: String,
    /// The robot frame.
    pub base_frame: String,
}

impl Default for WaypointPolicySettings {
    fn default() -> Self {
        Self {
            safety: SafetySettings {
                required_inputs: vec![SafetyInput::Odom],
                ..SafetySettings::default()
            },
            variant: "lpc".into(),
            conditioned: false,
            tolerance_m: 0.3,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
        }
    }
}

impl WaypointPolicySettings {
    /// The model contract this configuration implies.
    pub fn policy_config(&self) -> Result<PolicyConfig, SettingsError> {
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
        Ok(PolicyConfig::waypoint(variant, self.conditioned))
    }
}

/// A waypoint message the pipeline cannot use.
#[derive(Debug, thiserror::Error)]
pub enum WaypointError {
    /// The waypoints are in a frame the pipeline cannot relate to odometry (no tf here).
    #[error("waypoints in frame `{frame}`: only `{odom}` (or empty) and `{base}` are supported")]
    Frame {
        /// Their frame.
        frame: String,
        /// The odometry frame.
        odom: String,
        /// The robot frame.
        base: String,
    },
    /// Robot-frame waypoints before any odometry.
    #[error("waypoints in `{0}` arrived before any odometry: cannot place them")]
    NoPose(String),
    /// The policy failed.
    #[error("policy step failed: {0}")]
    Policy(#[from] PolicyError),
}

/// One control tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct WaypointCycle {
    /// The command, the safety verdict, the policy's output and the odometry and route
    /// messages the tick rested on (no grid).
    pub tick: Cycle,
    /// Progress along the route.
    pub route: RouteState,
}

/// The pipeline state.
#[derive(Debug)]
pub struct WaypointPolicyPipeline {
    settings: WaypointPolicySettings,
    policy: Policy,
    /// Observation, safety filter and last command: the path training and evaluation share.
    path: CommandPath,
    route: Route,
    pose: Option<Pose2>,
    /// The latest odometry taken and the routes counted, as the status records them.
    inputs: InputsSeen,
}

impl WaypointPolicyPipeline {
    /// Builds the pipeline around a loaded, contract-checked policy.
    pub fn new(settings: &WaypointPolicySettings, policy: Policy) -> Result<Self, SettingsError> {
        Ok(Self {
            path: CommandPath::new(
                Task::WAYPOINT,
                &GridGeometry::NONE,
                settings.conditioned,
                settings.safety.clone(),
            )?,
            settings: settings.clone(),
            policy,
            route: Route::default(),
            pose: None,
            inputs: InputsSeen {
                routes: Some(RoutesTaken::default()),
                ..InputsSeen::default()
            },
        })
    }

    /// The control rate the model states, Hz.
    pub fn control_rate_hz(&self) -> f32 {
        self.policy.control_rate_hz()
    }

    /// Changes the safety limits and the waypoint tolerance while running.
    pub fn set_runtime(&mut self, settings: &WaypointPolicySettings) -> Result<(), SettingsError> {
        if !(settings.tolerance_m.is_finite() && settings.tolerance_m > 0.0) {
            return Err(SettingsError::new(
                "tolerance_m",
                format!(
                    "must be a positive distance, found {}",
                    settings.tolerance_m
                ),
            ));
        }
        self.path
            .safety_mut()
            .set_settings(settings.safety.clone())?;
        self.settings.tolerance_m = settings.tolerance_m;
        Ok(())
    }

    /// The safety filter (input ages for diagnostics).
    pub fn safety(&self) -> &SafetyFilter {
        self.path.safety()
    }

    /// The route being followed.
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// Odometry arrived.
    pub fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        let p = super::planar_pose(&odom.pose.pose);
        if p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite() {
            self.pose = Some(p);
            let stamp_ns = phantom_core::time::ns_from_time(&odom.header.stamp);
            self.inputs.odom = Some(InputSeen { stamp_ns, recv_ns });
            self.path
                .safety_mut()
                .note_input(SafetyInput::Odom, recv_ns);
        }
    }

    fn to_odom(&self, frame: &str, points: Vec<[f64; 2]>) -> Result<Vec<[f64; 2]>, WaypointError> {
        let s = &self.settings;
        if frame.is_empty() || frame == s.odom_frame {
            Ok(points)
        } else if frame == s.base_frame {
            let pose = self
                .pose
                .ok_or_else(|| WaypointError::NoPose(frame.to_owned()))?;
            Ok(points.into_iter().map(|p| pose.to_world(p)).collect())
        } else {
            Err(WaypointError::Frame {
                frame: frame.to_owned(),
                odom: s.odom_frame.clone(),
                base: s.base_frame.clone(),
            })
        }
    }

    /// A route: replaces the current one, unless it is the one being followed, republished
    /// (its progress is then kept; planners republish unchanged routes).
    pub fn set_path(&mut self, path: &Path) -> Result<RouteUpdate, WaypointError> {
        if let Some(r) = &mut self.inputs.routes {
            r.paths += 1;
        }
        let points = path
            .poses
            .iter()
            .map(|p| [p.pose.position.x, p.pose.position.y])
            .collect();
        let points = self.to_odom(&path.header.frame_id, points)?;
        Ok(self.route.replace(points, self.settings.tolerance_m))
    }

    /// A single goal: replaces the current route, unless it is that goal alone, republished.
    pub fn set_goal(&mut self, goal: &PoseStamped) -> Result<RouteUpdate, WaypointError> {
        if let Some(r) = &mut self.inputs.routes {
            r.goals += 1;
        }
        let points = vec![[goal.pose.position.x, goal.pose.position.y]];
        let points = self.to_odom(&goal.header.frame_id, points)?;
        Ok(self.route.replace(points, self.settings.tolerance_m))
    }

    /// One control tick at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) -> (WaypointCycle, Option<WaypointError>) {
        let route = self
            .pose
            .map_or(RouteState::Idle, |p| self.route.update(&p));
        let target = self.pose.and_then(|p| self.route.observation(&p));
        if let Some(w) = target {
            self.path.observation_mut().set_waypoint(w);
        }
        let (tick, error) = self.path.tick(&mut self.policy, target.is_some(), now_ns);
        (
            WaypointCycle {
                tick: Cycle {
                    cmd: tick.cmd,
                    status: tick.status,
                    policy: tick.policy,
                    grid_stamp_ns: None,
                    grid_imu_stamp_ns: None,
                    inputs: self.inputs,
                },
                route,
            },
            error.map(WaypointError::Policy),
        )
    }

    /// Sets the odometry's receive time to what a recorded tick says the live node had
    /// (replay: the recorder received it at another time).
    pub fn restore_receive_times(&mut self, seen: &InputsSeen) {
        if let (Some(s), Some(mine)) = (seen.odom, &mut self.inputs.odom) {
            self.path
                .safety_mut()
                .restore_input(SafetyInput::Odom, s.recv_ns);
            mine.recv_ns = s.recv_ns;
        }
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.path.stop()
    }
}

impl WaypointCycle {
    /// The status the node publishes for this tick at `t_ns`.
    pub fn status_at(&self, t_ns: u64, compute_ms: Option<f64>) -> CycleStatus {
        CycleStatus {
            route: Some(self.route.into()),
            ..CycleStatus::of(&self.tick, t_ns, compute_ms)
        }
    }
}

impl NodePipeline for WaypointPolicyPipeline {
    const INPUTS: &'static [NodeInput] = &[NodeInput::Odom, NodeInput::Path, NodeInput::Goal];
    fn needs(&self) -> &'static [NodeInput] {
        &[NodeInput::Odom]
    }
    fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        Self::on_odom(self, odom, recv_ns);
    }
    fn on_path(&mut self, path: &Path, _recv_ns: u64) -> Result<(), PipelineError> {
        self.set_path(path).map(|_| ()).map_err(Into::into)
    }
    fn on_goal(&mut self, goal: &PoseStamped, _recv_ns: u64) -> Result<(), PipelineError> {
        self.set_goal(goal).map(|_| ()).map_err(Into::into)
    }
    fn restore_receive_times(&mut self, seen: &InputsSeen) {
        Self::restore_receive_times(self, seen);
    }
    fn control_rate_hz(&self) -> f32 {
        Self::control_rate_hz(self)
    }
    fn latent(&self) -> &[f32] {
        self.policy.latent()
    }
    fn safety(&self) -> &SafetyFilter {
        Self::safety(self)
    }
    fn stop(&mut self) -> VelocityCommand {
        Self::stop(self)
    }
    fn node_tick(&mut self, now_ns: u64) -> NodeTick {
        let (cycle, error) = self.tick(now_ns);
        NodeTick {
            status: cycle.status_at(now_ns, None),
            cycle: cycle.tick,
            error: error.map(Into::into),
            events: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: u64 = 1_700_000_000_000_000_000;

    /// The pipeline around a known linear controller (v = 0.6·x, ω = 2.5·y of the waypoint).
    fn pipeline() -> WaypointPolicyPipeline {
        let f = phantom_policy::fixtures::Fixture::waypoint_linear();
        let settings = WaypointPolicySettings::default();
        let config = settings.policy_config().expect("config");
        assert_eq!(config, f.config, "the fixture is what the pipeline takes");
        let policy =
            Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &config).expect("policy");
        WaypointPolicyPipeline::new(&settings, policy).expect("pipeline")
    }

    fn odom_at(x: f64, y: f64, t_ns: u64) -> Odometry {
        let state = phantom_core::expert::RobotState {
            x_m: x,
            y_m: y,
            ..Default::default()
        };
        crate::test_msgs::odom(&state, t_ns)
    }

    fn path(points: &[[f64; 2]]) -> Path {
        crate::test_msgs::route("odom", points)
    }

    #[test]
    fn a_route_republished_unchanged_keeps_its_progress_and_is_counted() {
        let mut p = pipeline();
        let route = path(&[[1.0, 0.0], [2.0, 0.0]]);
        assert_eq!(p.set_path(&route).expect("route"), RouteUpdate::Replaced);
        p.on_odom(&odom_at(0.0, 0.0, T0), T0);
        let (c, err) = p.tick(T0 + 1);
        assert!(err.is_none());
        assert!(matches!(c.route, RouteState::Following { index: 0, .. }));
        p.on_odom(&odom_at(1.0, 0.0, T0 + 100), T0 + 100);
        assert_eq!(p.set_path(&route).expect("route"), RouteUpdate::Unchanged);
        let (c, _) = p.tick(T0 + 200);
        assert!(matches!(c.route, RouteState::Following { index: 1, .. }));
        // A goal replaces the route; each message is counted, a refused one too.
        let goal = PoseStamped::default();
        assert_eq!(p.set_goal(&goal).expect("goal"), RouteUpdate::Replaced);
        let mut elsewhere = path(&[[5.0, 5.0]]);
        elsewhere.header.frame_id = "map".into();
        assert!(p.set_path(&elsewhere).is_err());
        let (c, _) = p.tick(T0 + 300);
        assert_eq!(
            c.tick.inputs.routes,
            Some(RoutesTaken { paths: 3, goals: 1 })
        );
    }

    #[test]
    fn the_status_carries_the_route_and_the_inputs_and_reads_back() {
        let mut p = pipeline();
        p.set_path(&path(&[[2.0, 0.5]])).expect("route");
        p.on_odom(&odom_at(0.0, 0.0, T0), T0 + 7);
        let (c, _) = p.tick(T0 + 1_000);
        let status = c.status_at(T0 + 1_000, Some(0.5));
        let json: serde_json::Value = serde_json::from_str(&status.to_json()).expect("json");
        // What /phantom/status has always said of the route.
        assert_eq!(json["route"]["state"], "following");
        assert_eq!(json["route"]["index"], 0);
        assert_eq!(json["t_ns"], T0 + 1_000);
        let odom = status.inputs.and_then(|i| i.odom).expect("odom seen");
        assert_eq!((odom.stamp_ns, odom.recv_ns), (Some(T0), T0 + 7));
        assert_eq!(CycleStatus::parse(&status.to_json()), Some(status));
    }

    #[test]
    fn a_replay_ages_odometry_by_the_live_receive_time() {
        // Live, the tick 0.25 s after the odometry found it stale (0.2 s timeout); the
        // recorder received it 0.1 s later, which alone would not be stale.
        let route = path(&[[2.0, 0.5]]);
        let mut live = pipeline();
        live.set_path(&route).expect("route");
        live.on_odom(&odom_at(0.0, 0.0, T0), T0);
        let t = T0 + 250_000_000;
        let (live_cycle, _) = live.tick(t);
        assert!(live_cycle.tick.status.is_zeroed());
        let mut replay = pipeline();
        replay.set_path(&route).expect("route");
        replay.on_odom(&odom_at(0.0, 0.0, T0), T0 + 100_000_000);
        replay.restore_receive_times(&live_cycle.tick.inputs);
        assert_eq!(replay.tick(t).0, live_cycle);
    }
}
