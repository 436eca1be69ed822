//! Odometry + waypoints → encoder → frozen decoder → safety: the waypoint-following pipeline.
//!
//! The observation is the current waypoint in the robot frame (x forward, y left, m), from
//! [`phantom_core::route::Route`] — the same builder the simulator's waypoint task uses — plus
//! the last command for a conditioned decoder. Waypoints arrive as a `nav_msgs/Path` (followed
//! in order) or a single `geometry_msgs/PoseStamped` goal; either replaces the route. Waypoints
//! in the odometry frame (or with an empty frame) are used as they are; waypoints in the robot
//! frame are fixed in the odometry frame at the pose the robot has when they arrive.
use phantom_core::route::{Pose2, Route, RouteState, RouteUpdate};
use phantom_core::safety::{
    SafetyFilter, SafetyInput, SafetySettings, SafetyStatus, VelocityCommand,
};
use phantom_core::SettingsError;
use phantom_msgs::{Odometry, Path, PoseStamped};
use phantom_policy::{
    CommandPath, GridGeometry, ObservationSpec, Policy, PolicyConfig, PolicyError, PolicyOutput,
    Task, Variant,
};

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
        let obs = ObservationSpec::new(Task::Waypoint, &GridGeometry::NONE, self.conditioned);
        Ok(PolicyConfig {
            task: Task::Waypoint,
            variant,
            conditioned: self.conditioned,
            obs_dim: obs.len,
            obs_layout: obs.layout,
            obs_units: obs.units,
            grid: None,
            grid_frame: None,
            control_rate_hz: None,
            action_scale: None,
        })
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
    /// The command to publish.
    pub cmd: VelocityCommand,
    /// Why the safety filter changed it, if it did.
    pub status: SafetyStatus,
    /// The policy's output before safety, when it ran.
    pub policy: Option<PolicyOutput>,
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
}

impl WaypointPolicyPipeline {
    /// Builds the pipeline around a loaded, contract-checked policy.
    pub fn new(settings: &WaypointPolicySettings, policy: Policy) -> Result<Self, SettingsError> {
        Ok(Self {
            path: CommandPath::new(
                Task::Waypoint,
                &GridGeometry::NONE,
                settings.conditioned,
                settings.safety.clone(),
            )?,
            settings: settings.clone(),
            policy,
            route: Route::default(),
            pose: None,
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
                cmd: tick.cmd,
                status: tick.status,
                policy: tick.policy,
                route,
            },
            error.map(WaypointError::Policy),
        )
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.path.stop()
    }
}
