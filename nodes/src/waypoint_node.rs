//! The `waypoint` node: odometry + waypoints → encoder → frozen decoder → safety → `/cmd_vel`.
//!
//! Subscribes `/dlio/odom_node/odom` (Odometry, sensor QoS), `/phantom/waypoints`
//! (nav_msgs/Path, followed in order) and `/goal_pose` (PoseStamped, what RViz and Foxglove
//! send); publishes `/cmd_vel` and `/phantom/status` (String: one JSON object per cycle with the
//! route state). SIGINT/SIGTERM publish a zero command before exit.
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
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_params::{self, ServedParams};
use crate::{node_common, params, ros_args::RosArgs};
use phantom_pipelines::waypoint_policy::{WaypointPolicyPipeline, WaypointPolicySettings};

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
            model_dir: "waypoint".into(),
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

fn state_json(route: &RouteState) -> serde_json::Value {
    match route {
        RouteState::Idle => serde_json::json!({"state": "idle"}),
        RouteState::Following { index, distance_m } => {
            serde_json::json!({"state": "following", "index": index, "distance_m": distance_m})
        }
        RouteState::Done => serde_json::json!({"state": "done"}),
    }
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

/// Runs `waypoint` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let (p, node_name) = configure(&args)?;
    let settings = p.pipeline();
    let config = settings.policy_config()?;
    let (policy, dir) = node_common::load_policy(&p.model_dir, &config)?;
    let mut pipeline = WaypointPolicyPipeline::new(&settings, policy)?;
    let rate_hz = f64::from(pipeline.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }
    const RUNTIME: &[&str] = &[
        "safety.max_v_m_s",
        "safety.max_omega_rad_s",
        "safety.max_accel_m_s2",
        "safety.max_angular_accel_rad_s2",
        "safety.max_rate_dt_s",
        "safety.odom_timeout_s",
        "tolerance_m",
    ];
    let served = ServedParams {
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
    };
    let (options, mut live) = ros_params::node_options(&p, served);
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let mut odom_sub =
        ros.subscribe::<Odometry>(&args.remap("/dlio/odom_node/odom"), &sensor_qos())?;
    let mut path_sub =
        ros.subscribe::<Path>(&args.remap("/phantom/waypoints"), &reliable_qos(5))?;
    let mut goal_sub = ros.subscribe::<PoseStamped>(&args.remap("/goal_pose"), &reliable_qos(5))?;
    let cmd_name = args.remap("/cmd_vel");
    let cmd_pub = CmdVelPublisher::new(&mut ros, &cmd_name, p.stamped_cmd_vel, &p.base_frame)?;
    let status_pub =
        ros.publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?;
    let term = shutdown_flag()?;
    let mut poll = Poll::new().context("creating the poller")?;
    poll.registry()
        .register(&mut odom_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut path_sub, Token(1), Interest::READABLE)?;
    poll.registry()
        .register(&mut goal_sub, Token(2), Interest::READABLE)?;
    let mut events = Events::with_capacity(16);
    ros.log(
        LogLevel::Info,
        &format!(
            "{node_name}: models {} ({:?}), {rate_hz} Hz, domain {}, cmd_vel on {cmd_name} ({})",
            dir.display(),
            config.variant,
            ros.domain_id,
            cmd_pub.kind()
        ),
    );
    let period_ns = (1e9 / rate_hz) as u64;
    let mut next_tick_ns = ros.now_ns() + period_ns;
    let mut errors = ThrottledLog::default();
    let mut last_state = RouteState::Idle;
    while !term.load(Ordering::Relaxed) {
        let wait = Duration::from_nanos(next_tick_ns.saturating_sub(ros.now_ns()).min(50_000_000));
        if let Err(e) = poll.poll(&mut events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        while let Ok(Some((odom, _))) = odom_sub.take() {
            diagnostics.count("odom");
            pipeline.on_odom(&odom, ros.now_ns());
        }
        while let Ok(Some((path, _))) = path_sub.take() {
            match pipeline.set_path(&path) {
                Ok(RouteUpdate::Unchanged) => {}
                Ok(RouteUpdate::Replaced) => ros.log(
                    LogLevel::Info,
                    &format!(
                        "new route: {} waypoints",
                        pipeline.route().waypoints().len()
                    ),
                ),
                Err(e) => errors.error(&ros, e.to_string(), ros.now_ns()),
            }
        }
        while let Ok(Some((goal, _))) = goal_sub.take() {
            match pipeline.set_goal(&goal) {
                Ok(RouteUpdate::Unchanged) => {}
                Ok(RouteUpdate::Replaced) => ros.log(LogLevel::Info, "new goal"),
                Err(e) => errors.error(&ros, e.to_string(), ros.now_ns()),
            }
        }
        let now_ns = ros.now_ns();
        if let Some(changed) = live.changed() {
            match pipeline.set_runtime(&changed.pipeline()) {
                Ok(()) => ros.log(
                    LogLevel::Info,
                    &format!(
                        "{node_name}: now v ≤ {} m/s, |ω| ≤ {} rad/s, tolerance {} m",
                        changed.safety.max_v_m_s,
                        changed.safety.max_omega_rad_s,
                        changed.tolerance_m
                    ),
                ),
                Err(e) => errors.error(&ros, format!("{node_name}: new settings: {e}"), now_ns),
            }
        }
        if now_ns < next_tick_ns {
            continue;
        }
        let started = Instant::now();
        let (cycle, error) = pipeline.tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        diagnostics.count("tick");
        diagnostics.compute_ms(compute_ms);
        if let Some(e) = &error {
            errors.error(&ros, e.to_string(), now_ns);
        }
        if cycle.status.is_zeroed() && cycle.route != RouteState::Idle {
            errors.warn_as(
                &ros,
                "zeroed",
                format!("{node_name}: command {}", cycle.status),
                now_ns,
            );
        }
        if diagnostics.due(now_ns) {
            let (level, message) = if error.is_some() {
                (Level::Error, "policy step failed".to_owned())
            } else if cycle.status.is_zeroed() && cycle.route != RouteState::Idle {
                (Level::Warn, format!("holding still: {}", cycle.status))
            } else {
                (Level::Ok, state_json(&cycle.route).to_string())
            };
            let values = vec![
                ("model_dir".to_owned(), dir.display().to_string()),
                ("control_rate_hz".to_owned(), format!("{rate_hz}")),
                ("safety".to_owned(), cycle.status.to_string()),
                (
                    "odom_age_s".to_owned(),
                    age_text(pipeline.safety().input_age_ns(SafetyInput::Odom, now_ns)),
                ),
            ];
            diagnostics.publish(now_ns, level, message, values);
        }
        if let Err(e) = cmd_pub.publish(cycle.cmd, now_ns) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            errors.error(&ros, e.to_string(), now_ns);
        }
        if cycle.route == RouteState::Done && last_state != RouteState::Done {
            ros.log(LogLevel::Info, "route done");
        }
        last_state = cycle.route;
        let status = serde_json::json!({
            "t_ns": now_ns,
            "route": state_json(&cycle.route),
            "policy": cycle.policy.map(|o| [o.v_m_s, o.omega_rad_s]),
            "cmd": [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            "safety": cycle.status.to_string(),
            "compute_ms": compute_ms,
        });
        let _ = status_pub.publish(StringMsg {
            data: status.to_string(),
        });
        next_tick_ns = node_common::next_tick_ns(next_tick_ns, now_ns, period_ns);
    }
    pipeline.stop();
    cmd_pub.stop(&ros, &node_name)
}
