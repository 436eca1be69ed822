//! The `waypoint` node: odometry + waypoints → encoder → frozen decoder → safety → `/cmd_vel`.
//!
//! Subscribes `/dlio/odom_node/odom` (Odometry, sensor QoS), `/phantom/waypoints`
//! (nav_msgs/Path, followed in order) and `/goal_pose` (PoseStamped, what RViz and Foxglove
//! send); publishes `/cmd_vel` and `/phantom/status` (String: one JSON object per cycle with the
//! route state). SIGINT/SIGTERM publish a zero command before exit. Managed: `configure` loads
//! the models, only an active node publishes commands (a lifecycle manager may hand the robot
//! between it and another driver). The loop is [`crate::node_loop`]'s; this file is the node's
//! parameters and its [`Served`] hooks.
use std::time::Instant;

use anyhow::{anyhow, Result};
use phantom_core::route::{RouteState, RouteUpdate};
use phantom_core::safety::SafetyInput;
use phantom_msgs::StringMsg;
use ros2_client::ros2::LogLevel;
use serde::Deserialize;

use crate::dds::reliable_qos;
use crate::diagnostics::{age_text, Level};
use crate::node_loop::{
    self, Cadence, CatchUp, Cx, Input, LoopSettings, Msg, Received, Served, Taken,
};
use crate::ros_params::ServedParams;
use crate::{node_common, params, ros_args::RosArgs};
use phantom_pipelines::status::CycleStatus;
use phantom_pipelines::waypoint_policy::{WaypointPolicyPipeline, WaypointPolicySettings};
use ros2_client::Publisher;

/// Parameters of `waypoint`.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaypointNodeParams {
    /// Folder with `encoder.onnx` and `decoder.onnx` (relative: under share/phantom/models).
    pub model_dir: String,
    /// Publish TwistStamped instead of Twist.
    pub stamped_cmd_vel: bool,
    /// Safety filter (requires odometry by default).
    pub safety: phantom_core::safety::SafetySettings,
    /// Latent variant the models must be (`lpc`, `vq-lpc`, `direct`). Unset: the model's.
    pub variant: String,
    /// Whether the decoder takes the last action. Unset: the model's.
    pub conditioned: bool,
    /// A waypoint counts as reached within this distance, m.
    pub tolerance_m: f64,
    /// The odometry frame (the waypoints' frame).
    pub odom_frame: String,
    /// The robot frame.
    pub base_frame: String,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl Default for WaypointNodeParams {
    fn default() -> Self {
        let w = WaypointPolicySettings::default();
        Self {
            model_dir: phantom_policy::Task::WAYPOINT.spec().bundled_model.into(),
            stamped_cmd_vel: false,
            safety: w.safety,
            variant: w.variant,
            conditioned: w.conditioned,
            tolerance_m: w.tolerance_m,
            odom_frame: w.odom_frame,
            base_frame: w.base_frame,
            use_sim_time: false,
        }
    }
}

impl WaypointNodeParams {
    /// The pipeline's part of the parameters.
    pub fn pipeline(&self) -> WaypointPolicySettings {
        WaypointPolicySettings {
            safety: self.safety.clone(),
            variant: self.variant.clone(),
            conditioned: self.conditioned,
            tolerance_m: self.tolerance_m,
            odom_frame: self.odom_frame.clone(),
            base_frame: self.base_frame.clone(),
        }
    }
}

/// The route part of a status as the diagnostics message (`{"state":"done"}`).
fn route_text(status: &CycleStatus) -> String {
    status
        .route
        .and_then(|r| serde_json::to_string(&r).ok())
        .unwrap_or_default()
}

/// The waypoint node's parameters (its layers, module `params`) with the variant and
/// conditioning of its model unless set, and the node's name.
pub fn configure(args: &RosArgs) -> Result<(WaypointNodeParams, String)> {
    let mut layered = params::load_layered::<WaypointNodeParams>("waypoint", args)?;
    let dir = node_common::find_model_dir(&layered.settings.model_dir)?;
    let contract = phantom_policy::read_contract(&dir.join("encoder.onnx"))?;
    let (mut variant, mut conditioned) = (
        layered.settings.variant.clone(),
        layered.settings.conditioned,
    );
    crate::model_params::adopt_variant(&layered, &mut variant, &mut conditioned, &contract, &dir)?;
    layered.settings.variant = variant;
    layered.settings.conditioned = conditioned;
    Ok((layered.settings, layered.node))
}

/// The node's pipeline for `p`: its models loaded and checked against the configuration
/// (what the live node makes on `configure`, and its replay).
pub fn pipeline_of(p: &WaypointNodeParams) -> Result<WaypointPolicyPipeline> {
    let settings = p.pipeline();
    let dir = node_common::find_model_dir(&p.model_dir)?;
    let (policy, _) =
        node_common::load_policy(&dir.display().to_string(), &settings.policy_config()?)?;
    let pipeline = WaypointPolicyPipeline::new(&settings, policy)?;
    let rate_hz = f64::from(pipeline.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }
    Ok(pipeline)
}

/// The parameters `waypoint` lets an operator change while it drives.
const RUNTIME: &[&str] = &[
    "safety.max_v_m_s",
    "safety.max_omega_rad_s",
    "safety.max_accel_m_s2",
    "safety.max_angular_accel_rad_s2",
    "safety.max_rate_dt_s",
    "safety.odom_timeout_s",
    "tolerance_m",
];

fn served() -> ServedParams<WaypointNodeParams> {
    ServedParams {
        runtime: RUNTIME,
        validate: |p: &WaypointNodeParams| {
            p.safety.validate().map_err(|e| e.to_string())?;
            if p.tolerance_m.is_finite() && p.tolerance_m > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "must be a positive distance, found {}",
                    p.tolerance_m
                ))
            }
        },
    }
}

/// The waypoint node as the loop serves it: `/phantom/status`, and what its status reports.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct WaypointNode {
    status: Publisher<StringMsg>,
    cmd_topic: String,
    model_dir: String,
    describe: String,
    last_state: RouteState,
}

impl Served for WaypointNode {
    type Pipeline = WaypointPolicyPipeline;
    type Params = WaypointNodeParams;

    fn inputs(&self) -> Vec<Input> {
        crate::node_loop::pipeline_inputs::<WaypointPolicyPipeline>()
    }

    fn take(
        &mut self,
        p: &mut WaypointPolicyPipeline,
        msg: Msg<'_>,
        at: Received,
        cx: &mut Cx<'_>,
    ) -> Result<Taken> {
        let update = match msg {
            Msg::Odom(odom) => {
                cx.diagnostics.count("odom");
                p.on_odom(odom, at.recv_ns);
                return Ok(Taken::Taken);
            }
            Msg::Path(path) => p.set_path(path).map(|u| {
                (u == RouteUpdate::Replaced)
                    .then(|| format!("new route: {} waypoints", p.route().waypoints().len()))
            }),
            Msg::Goal(goal) => p
                .set_goal(goal)
                .map(|u| (u == RouteUpdate::Replaced).then(|| "new goal".to_owned())),
            _ => return Ok(Taken::Taken),
        };
        Ok(match update {
            Ok(Some(line)) => {
                cx.ros.log(LogLevel::Info, &line);
                Taken::Taken
            }
            Ok(None) => Taken::Taken,
            Err(e) => Taken::Refused(e.to_string()),
        })
    }

    fn cadence(&self, p: &WaypointPolicyPipeline) -> Cadence {
        Cadence::Timer {
            period_ns: (1e9 / f64::from(p.control_rate_hz())) as u64,
            catch_up: CatchUp::Skip,
            on_ready: false,
        }
    }

    /// One tick: the command, `/diagnostics` and `/phantom/status`.
    fn tick(
        &mut self,
        pipeline: &mut WaypointPolicyPipeline,
        now_ns: u64,
        cx: &mut Cx<'_>,
    ) -> Result<()> {
        let started = Instant::now();
        let (cycle, error) = pipeline.tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        let status = cycle.status_at(now_ns, Some(compute_ms));
        cx.diagnostics.count("tick");
        cx.diagnostics.compute_ms(compute_ms);
        if let Some(e) = &error {
            cx.errors.error(cx.ros, e.to_string(), now_ns);
        }
        let holding = cycle.tick.status.is_zeroed() && cycle.route != RouteState::Idle;
        if holding {
            let line = format!("{}: command {}", cx.node, cycle.tick.status);
            cx.errors.warn_as(cx.ros, "zeroed", line, now_ns);
        }
        if cx.diagnostics.due(now_ns) {
            let (level, message) = if error.is_some() {
                (Level::Error, "policy step failed".to_owned())
            } else if holding {
                (Level::Warn, format!("holding still: {}", cycle.tick.status))
            } else {
                (Level::Ok, route_text(&status))
            };
            let values = vec![
                ("model_dir".to_owned(), self.model_dir.clone()),
                ("lifecycle".to_owned(), "active".to_owned()),
                (
                    "control_rate_hz".to_owned(),
                    format!("{}", pipeline.control_rate_hz()),
                ),
                ("safety".to_owned(), cycle.tick.status.to_string()),
                (
                    "odom_age_s".to_owned(),
                    age_text(pipeline.safety().input_age_ns(SafetyInput::Odom, now_ns)),
                ),
            ];
            cx.diagnostics.publish(now_ns, level, message, values);
        }
        cx.command(cycle.tick.cmd, now_ns);
        if cycle.route == RouteState::Done && self.last_state != RouteState::Done {
            cx.ros.log(LogLevel::Info, "route done");
        }
        self.last_state = cycle.route;
        let _ = self.status.publish(StringMsg {
            data: status.to_json(),
        });
        Ok(())
    }

    fn apply(
        &mut self,
        p: &mut WaypointPolicyPipeline,
        changed: &WaypointNodeParams,
    ) -> Result<String, String> {
        p.set_runtime(&changed.pipeline())
            .map_err(|e| format!("new settings: {e}"))?;
        Ok(format!(
            "now v ≤ {} m/s, |ω| ≤ {} rad/s, tolerance {} m",
            changed.safety.max_v_m_s, changed.safety.max_omega_rad_s, changed.tolerance_m
        ))
    }

    fn inactive_values(&self) -> Vec<(String, String)> {
        vec![("model_dir".to_owned(), self.model_dir.clone())]
    }

    fn started(&mut self, state: &str, cx: &mut Cx<'_>) -> Result<Vec<String>> {
        Ok(vec![cx.commanding_line(
            &self.describe,
            &self.cmd_topic,
            state,
        )])
    }

    fn stop(&mut self, p: &mut WaypointPolicyPipeline) {
        p.stop();
    }
}

/// Runs `waypoint` until SIGINT/SIGTERM; managed as every node is ([`crate::node_loop`]).
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let (p, node_name) = configure(&args)?;
    let config = p.pipeline().policy_config()?;
    let dir = node_common::find_model_dir(&p.model_dir)?;
    let mut make = |changed: Option<&WaypointNodeParams>| -> Result<WaypointPolicyPipeline> {
        let mut pipeline = pipeline_of(&p)?;
        if let Some(c) = changed {
            pipeline.set_runtime(&c.pipeline())?;
        }
        Ok(pipeline)
    };
    let settings = LoopSettings {
        node: node_name,
        cmd_vel: Some((p.stamped_cmd_vel, p.base_frame.clone())),
        diagnostics: true,
        autostart: params::node_level("waypoint", &args)?.autostart,
    };
    node_loop::serve(&mut make, &p, served(), &settings, &args, |ros| {
        Ok(WaypointNode {
            status: ros
                .publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?,
            cmd_topic: args.remap("/cmd_vel"),
            model_dir: dir.display().to_string(),
            describe: format!("models {} ({:?})", dir.display(), config.variant),
            last_state: RouteState::Idle,
        })
    })
}
