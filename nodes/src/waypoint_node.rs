//! The `waypoint` node: odometry + waypoints → encoder → frozen decoder → safety → `/cmd_vel`.
//!
//! Subscribes `/dlio/odom_node/odom` (Odometry, sensor QoS), `/phantom/waypoints`
//! (nav_msgs/Path, followed in order) and `/goal_pose` (PoseStamped, what RViz and Foxglove
//! send); publishes `/cmd_vel` and `/phantom/status` (String: one JSON object per cycle with the
//! route state). SIGINT/SIGTERM publish a zero command before exit. Managed: `configure` loads
//! the models, only an active node publishes commands (a lifecycle manager may hand the robot
//! between it and another driver).
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context as _, Result};
use phantom_core::route::{RouteState, RouteUpdate};
use phantom_core::safety::SafetyInput;
use phantom_msgs::{Odometry, Path, PoseStamped, StringMsg};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use serde::Deserialize;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::diagnostics::{age_text, Diagnostics, Level};
use crate::lifecycle::Callback;
use crate::lifecycle_server::LifecycleServer;
use crate::lifecycle_slot::PipelineSlot;
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_params::{self, ServedParams};
use crate::{node_common, params, ros_args::RosArgs};
use phantom_pipelines::status::CycleStatus;
use phantom_pipelines::waypoint_policy::{WaypointPolicyPipeline, WaypointPolicySettings};
use ros2_client::{Publisher, Subscription};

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

/// The node's DDS ends.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct Io {
    odom: Subscription<Odometry>,
    path: Subscription<Path>,
    goal: Subscription<PoseStamped>,
    cmd: CmdVelPublisher,
    status: Publisher<StringMsg>,
    poll: Poll,
    events: Events,
}

impl Io {
    fn new(ros: &mut RosNode, p: &WaypointNodeParams, args: &RosArgs) -> Result<Self> {
        let mut io = Self {
            odom: ros.subscribe::<Odometry>(&args.remap("/dlio/odom_node/odom"), &sensor_qos())?,
            path: ros.subscribe::<Path>(&args.remap("/phantom/waypoints"), &reliable_qos(5))?,
            goal: ros.subscribe::<PoseStamped>(&args.remap("/goal_pose"), &reliable_qos(5))?,
            cmd: CmdVelPublisher::new(
                ros,
                &args.remap("/cmd_vel"),
                p.stamped_cmd_vel,
                &p.base_frame,
            )?,
            status: ros
                .publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?,
            poll: Poll::new().context("creating the poller")?,
            events: Events::with_capacity(16),
        };
        let registry = io.poll.registry();
        registry.register(&mut io.odom, Token(0), Interest::READABLE)?;
        registry.register(&mut io.path, Token(1), Interest::READABLE)?;
        registry.register(&mut io.goal, Token(2), Interest::READABLE)?;
        Ok(io)
    }

    /// Hands odometry, routes and goals to `pipeline` (dropped while unconfigured).
    fn drain(
        &mut self,
        pipeline: Option<&mut WaypointPolicyPipeline>,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
        errors: &mut ThrottledLog,
    ) {
        let Some(pipeline) = pipeline else {
            while let Ok(Some(_)) = self.odom.take() {}
            while let Ok(Some(_)) = self.path.take() {}
            while let Ok(Some(_)) = self.goal.take() {}
            return;
        };
        while let Ok(Some((odom, _))) = self.odom.take() {
            diagnostics.count("odom");
            pipeline.on_odom(&odom, ros.now_ns());
        }
        while let Ok(Some((path, _))) = self.path.take() {
            match pipeline.set_path(&path) {
                Ok(RouteUpdate::Unchanged) => {}
                Ok(RouteUpdate::Replaced) => ros.log(
                    LogLevel::Info,
                    &format!(
                        "new route: {} waypoints",
                        pipeline.route().waypoints().len()
                    ),
                ),
                Err(e) => errors.error(ros, e.to_string(), ros.now_ns()),
            }
        }
        while let Ok(Some((goal, _))) = self.goal.take() {
            match pipeline.set_goal(&goal) {
                Ok(RouteUpdate::Unchanged) => {}
                Ok(RouteUpdate::Replaced) => ros.log(LogLevel::Info, "new goal"),
                Err(e) => errors.error(ros, e.to_string(), ros.now_ns()),
            }
        }
    }
}

/// Runs `waypoint` until SIGINT/SIGTERM; managed as the grid nodes are ([`crate::node_loop`]).
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let (p, node_name) = configure(&args)?;
    let autostart = params::node_level("waypoint", &args)?.autostart;
    let config = p.pipeline().policy_config()?;
    let dir = node_common::find_model_dir(&p.model_dir)?;
    let model_dir = dir.display().to_string();
    let mut make = |changed: Option<&WaypointNodeParams>| -> Result<WaypointPolicyPipeline> {
        let mut pipeline = pipeline_of(&p)?;
        if let Some(c) = changed {
            pipeline.set_runtime(&c.pipeline())?;
        }
        Ok(pipeline)
    };
    let (options, mut live) = ros_params::node_options(&p, served());
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let mut io = Io::new(&mut ros, &p, &args)?;
    let mut lifecycle = LifecycleServer::new(&mut ros, &args)?;
    let mut slot = PipelineSlot::new(&mut make);
    if autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| slot.on(c, Some(&io.cmd), &ros))?;
    }
    let term = shutdown_flag()?;
    ros.log(
        LogLevel::Info,
        &format!(
            "{node_name}: models {} ({:?}), domain {}, cmd_vel on {} ({}), {}",
            dir.display(),
            config.variant,
            ros.domain_id,
            args.remap("/cmd_vel"),
            io.cmd.kind(),
            lifecycle.state_label()
        ),
    );
    let mut ticker = Ticker {
        node: node_name.clone(),
        model_dir: model_dir.clone(),
        next_ns: None,
        errors: ThrottledLog::default(),
        last_state: RouteState::Idle,
    };
    while !term.load(Ordering::Relaxed) {
        let wait = ticker.wait(ros.now_ns(), lifecycle.is_active());
        if let Err(e) = io.poll.poll(&mut io.events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        lifecycle.serve(&ros, &mut |c: Callback| slot.on(c, Some(&io.cmd), &ros));
        io.drain(
            slot.pipeline.as_mut(),
            &ros,
            &mut diagnostics,
            &mut ticker.errors,
        );
        if let Some(changed) = live.changed() {
            ticker.apply(slot.pipeline.as_mut(), &changed, &ros);
            slot.changed = Some(changed);
        }
        let now_ns = ros.now_ns();
        match slot.pipeline.as_mut() {
            Some(pipeline) if lifecycle.is_active() => {
                if ticker.due(pipeline, now_ns) {
                    ticker.tick(pipeline, now_ns, &io, &ros, &mut diagnostics);
                    slot.drove = true;
                }
            }
            _ => {
                ticker.next_ns = None;
                let values = vec![("model_dir".to_owned(), ticker.model_dir.clone())];
                lifecycle.report_inactive(&mut diagnostics, now_ns, values);
            }
        }
    }
    if lifecycle.is_active() {
        if let Some(p) = slot.pipeline.as_mut() {
            p.stop();
        }
        io.cmd.stop(&ros, &node_name)
    } else {
        // Another node may be driving: an inactive node's zero would fight it.
        ros.log(
            LogLevel::Info,
            &format!("{node_name}: stopped ({})", lifecycle.state_label()),
        );
        Ok(())
    }
}

/// The control ticks of the active node.
#[derive(Debug)]
struct Ticker {
    node: String,
    model_dir: String,
    /// The next tick, ns (`None` until the first active cycle).
    next_ns: Option<u64>,
    errors: ThrottledLog,
    last_state: RouteState,
}

impl Ticker {
    fn wait(&self, now_ns: u64, active: bool) -> Duration {
        node_common::input_wait(self.next_ns.filter(|_| active), now_ns)
    }

    /// Whether a tick is due at `now_ns` (moving the timer on when it is).
    fn due(&mut self, pipeline: &WaypointPolicyPipeline, now_ns: u64) -> bool {
        let period_ns = (1e9 / f64::from(pipeline.control_rate_hz())) as u64;
        let next = *self.next_ns.get_or_insert(now_ns + period_ns);
        if now_ns < next {
            return false;
        }
        self.next_ns = Some(node_common::next_tick_ns(next, now_ns, period_ns));
        true
    }

    /// New runtime parameters for the pipeline.
    fn apply(
        &mut self,
        pipeline: Option<&mut WaypointPolicyPipeline>,
        changed: &WaypointNodeParams,
        ros: &RosNode,
    ) {
        let Some(pipeline) = pipeline else { return };
        match pipeline.set_runtime(&changed.pipeline()) {
            Ok(()) => ros.log(
                LogLevel::Info,
                &format!(
                    "{}: now v ≤ {} m/s, |ω| ≤ {} rad/s, tolerance {} m",
                    self.node,
                    changed.safety.max_v_m_s,
                    changed.safety.max_omega_rad_s,
                    changed.tolerance_m
                ),
            ),
            Err(e) => self.errors.error(
                ros,
                format!("{}: new settings: {e}", self.node),
                ros.now_ns(),
            ),
        }
    }

    /// One tick: the command, `/diagnostics` and `/phantom/status`.
    fn tick(
        &mut self,
        pipeline: &mut WaypointPolicyPipeline,
        now_ns: u64,
        io: &Io,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
    ) {
        let started = Instant::now();
        let (cycle, error) = pipeline.tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        let status = cycle.status_at(now_ns, Some(compute_ms));
        diagnostics.count("tick");
        diagnostics.compute_ms(compute_ms);
        if let Some(e) = &error {
            self.errors.error(ros, e.to_string(), now_ns);
        }
        let holding = cycle.tick.status.is_zeroed() && cycle.route != RouteState::Idle;
        if holding {
            self.errors.warn_as(
                ros,
                "zeroed",
                format!("{}: command {}", self.node, cycle.tick.status),
                now_ns,
            );
        }
        if diagnostics.due(now_ns) {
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
            diagnostics.publish(now_ns, level, message, values);
        }
        if let Err(e) = io.cmd.publish(cycle.tick.cmd, now_ns) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            self.errors.error(ros, e.to_string(), now_ns);
        }
        if cycle.route == RouteState::Done && self.last_state != RouteState::Done {
            ros.log(LogLevel::Info, "route done");
        }
        self.last_state = cycle.route;
        let _ = io.status.publish(StringMsg {
            data: status.to_json(),
        });
    }
}
