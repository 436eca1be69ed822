//! The `nmpc_expert` node: drives the robot with the NMPC along waypoints and records the
//! demonstration. Waypoints come from the `waypoints` parameter (list of [x, y] in `odom`) or a
//! nav_msgs/Path on `/phantom/waypoints` (which replaces them), as the `waypoint` node takes
//! them. It publishes `/cmd_vel` at the configuration's `dt_s` and `/phantom/reference` (Path)
//! when the route changes, and, with `output` set, records `/dlio/odom_node/odom`,
//! `/bno055/imu`, `/cmd_vel`, `/phantom/reference` and `/phantom/episode` (expert and
//! configuration id) in exactly the format `phantom sim` writes.
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{anyhow, Context as _, Result};
use phantom_bag::{BagWriter, WriterSettings};
use phantom_core::expert::{
    BrakeReason, NmpcExpert, NmpcExpertParams, NmpcSettings, NmpcStatus, RobotState,
};
use phantom_core::route::RouteUpdate;
use phantom_core::safety::{SafetyFilter, SafetyInput, SafetySettings, VelocityCommand};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, Path, StringMsg, Twist};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use serde::Deserialize;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::demo_format::{self, topics};
use crate::diagnostics::{age_text, Diagnostics, Level};
use crate::lifecycle::{Callback, Outcome, Primary};
use crate::lifecycle_server::LifecycleServer;
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_params::{self, ServedParams, SAFETY_RUNTIME};
use crate::{params, ros_args::RosArgs};

/// Parameters of `nmpc_expert` (`params/nmpc_expert.yaml`).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct NmpcNodeParams {
    /// Which configuration drives.
    pub config: String,
    /// Named configurations.
    pub configs: BTreeMap<String, NmpcSettings>,
    /// Predict with the twin's effects (from `twin_params`: lag, delay, yaw-rate gain, yaw
    /// bias, asymmetry, speed slip) and bound the commands by its limits, instead of the
    /// configurations' own `model` (see `NmpcSettings::with_twin`).
    pub model_from_twin: bool,
    /// Twin parameters file for `model_from_twin` (a path, or a file under
    /// `share/phantom/params`). Default `twin.yaml`.
    pub twin_params: String,
    /// Waypoints in `odom`, followed in order (a Path on /phantom/waypoints replaces them).
    pub waypoints: Vec<[f64; 2]>,
    /// Demonstration bag to record (`{stamp}` becomes the start time); empty: do not record.
    pub output: String,
    /// Publish TwistStamped instead of Twist.
    pub stamped_cmd_vel: bool,
    /// The robot frame.
    pub base_frame: String,
    /// Safety filter (requires odometry by default).
    pub safety: SafetySettings,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl Default for NmpcNodeParams {
    fn default() -> Self {
        let e = NmpcExpertParams::default();
        Self {
            config: e.config,
            configs: e.configs,
            model_from_twin: e.model_from_twin,
            twin_params: "twin.yaml".into(),
            waypoints: Vec::new(),
            output: String::new(),
            stamped_cmd_vel: false,
            base_frame: "base_link".into(),
            safety: SafetySettings {
                required_inputs: vec![SafetyInput::Odom],
                ..SafetySettings::default()
            },
            use_sim_time: false,
        }
    }
}

fn robot_state(o: &Odometry) -> RobotState {
    RobotState {
        x_m: o.pose.pose.position.x,
        y_m: o.pose.pose.position.y,
        theta_rad: o.pose.pose.orientation.yaw(),
        v_m_s: o.twist.twist.linear.x,
        omega_rad_s: o.twist.twist.angular.z,
    }
}

/// Runs `nmpc_expert` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args
        .node_name
        .clone()
        .unwrap_or_else(|| "nmpc_expert".to_owned());
    let p: NmpcNodeParams = params::load("nmpc_expert", &args)?;
    let mut expert_params = NmpcExpertParams {
        config: p.config.clone(),
        configs: p.configs.clone(),
        model_from_twin: p.model_from_twin,
    };
    if p.model_from_twin {
        let file = crate::install_layout::resolve(&p.twin_params, "params")
            .ok_or_else(|| anyhow!("{node_name}: twin_params {:?} not found", p.twin_params))?;
        let twin: TwinParams = params::load(
            "twin",
            &RosArgs {
                params_files: vec![file.clone()],
                ..RosArgs::default()
            },
        )
        .with_context(|| format!("twin parameters in {}", file.display()))?;
        expert_params.apply_twin(&twin);
    }
    expert_params
        .validate()
        .map_err(|e| anyhow!("parameters of {node_name}: {e}"))?;
    let settings = expert_params
        .selected()
        .cloned()
        .ok_or_else(|| anyhow!("no configuration {}", p.config))?;
    let mut expert = NmpcExpert::new(&settings).map_err(|e| anyhow!("{e}"))?;
    let mut safety = SafetyFilter::new(p.safety.clone())?;
    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &NmpcNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let (options, mut live) = ros_params::node_options(&p, served);
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let mut odom_sub = ros.subscribe::<Odometry>(&args.remap(topics::ODOM), &sensor_qos())?;
    let mut imu_sub = ros.subscribe::<Imu>(&args.remap(topics::IMU), &sensor_qos())?;
    let mut path_sub =
        ros.subscribe::<Path>(&args.remap("/phantom/waypoints"), &reliable_qos(5))?;
    let cmd_pub = CmdVelPublisher::new(
        &mut ros,
        &args.remap(topics::CMD_VEL),
        p.stamped_cmd_vel,
        &p.base_frame,
    )?;
    let ref_pub = ros.publisher::<Path>(&args.remap(topics::REFERENCE), &reliable_qos(1))?;
    let status_pub =
        ros.publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?;
    let mut writer = if p.output.is_empty() {
        None
    } else {
        let path = PathBuf::from(p.output.replace("{stamp}", &ros.now_ns().to_string()));
        let mut w = BagWriter::create(&path, WriterSettings::default())
            .with_context(|| format!("creating {}", path.display()))?;
        demo_format::add_topics(&mut w)?;
        Some(w)
    };
    // Managed: the expert and the demonstration bag are made at start (a bad configuration
    // fails `ros2 run` at once); the lifecycle gates the commands, so a lifecycle manager can
    // hand the robot between this node and another driver.
    let mut lifecycle = LifecycleServer::new(&mut ros, &args)?;
    let on = |c: Callback, ros: &RosNode| match c {
        Callback::Deactivate | Callback::Shutdown(Primary::Active) => {
            match cmd_pub.publish_zero(ros) {
                Ok(()) => Outcome::Success,
                Err(e) => Outcome::Error(e.to_string()),
            }
        }
        _ => Outcome::Success,
    };
    if params::node_level("nmpc_expert", &args)?.autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| on(c, &ros))?;
    }
    let term = shutdown_flag()?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut odom_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut imu_sub, Token(1), Interest::READABLE)?;
    poll.registry()
        .register(&mut path_sub, Token(2), Interest::READABLE)?;
    let mut events = Events::with_capacity(16);
    let mut errors = ThrottledLog::default();
    let mut episode = 0usize;
    let mut set_route = |expert: &mut NmpcExpert,
                         points: &[[f64; 2]],
                         ros: &RosNode,
                         writer: &mut Option<BagWriter>|
     -> Result<()> {
        // A route republished unchanged (as planners do) is no new route, nor a new episode.
        let update = expert
            .set_waypoints(points)
            .map_err(|e| anyhow!("waypoints: {e}"))?;
        if update == RouteUpdate::Unchanged {
            return Ok(());
        }
        let now = ros.now_ns();
        let path = demo_format::reference_msg(points, now);
        let _ = ref_pub.publish(path.clone());
        if let Some(w) = writer.as_mut() {
            let info = serde_json::json!({"expert": "nmpc", "config": p.config, "episode": episode, "source": "nmpc_expert"});
            w.write(
                topics::EPISODE,
                &StringMsg {
                    data: info.to_string(),
                },
                now,
                now,
            )?;
            w.write(topics::REFERENCE, &path, now, now)?;
        }
        episode += 1;
        ros.log(
            LogLevel::Info,
            &format!("route of {} waypoints ({})", points.len(), p.config),
        );
        Ok(())
    };
    if !p.waypoints.is_empty() {
        set_route(&mut expert, &p.waypoints, &ros, &mut writer)?;
    }
    ros.log(
        LogLevel::Info,
        &format!(
            "nmpc_expert: config {} (dt {} s, N {}), domain {}",
            p.config, settings.dt_s, settings.horizon, ros.domain_id
        ),
    );
    if p.model_from_twin {
        // Say what was taken from the twin: a calibration that does not reach the
        // prediction is the failure issue 18 found.
        let m = &settings.model;
        ros.log(
            LogLevel::Info,
            &format!(
                "nmpc_expert: model from {}: tau_v {} s, tau_omega {} s, omega gain {}, yaw bias {} rad/s, asymmetry {} rad/m, speed slip {} s/m, delay {} s; v in [{}, {}] m/s, |omega| <= {} rad/s",
                p.twin_params,
                m.tau_v_s,
                m.tau_omega_s,
                m.omega_gain,
                m.yaw_bias_rad_s,
                m.omega_per_v_rad_m,
                m.speed_slip_s_m,
                m.delay_s,
                settings.v_min_m_s,
                settings.v_max_m_s,
                settings.omega_max_rad_s
            ),
        );
    }
    let period_ns = (settings.dt_s * 1e9) as u64;
    let mut next_tick_ns = ros.now_ns() + period_ns;
    let mut state: Option<RobotState> = None;
    let mut solve_failures = 0u64;
    let mut failures_reported = 0u64;
    while !term.load(Ordering::Relaxed) {
        let wait = Duration::from_nanos(next_tick_ns.saturating_sub(ros.now_ns()).min(50_000_000));
        if let Err(e) = poll.poll(&mut events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        lifecycle.serve(&ros, &mut |c: Callback| on(c, &ros));
        while let Ok(Some((odom, info))) = odom_sub.take() {
            let now = ros.now_ns();
            diagnostics.count("odom");
            state = Some(robot_state(&odom));
            safety.note_input(SafetyInput::Odom, now);
            if let Some(w) = writer.as_mut() {
                let src = info
                    .source_timestamp()
                    .and_then(|t| u64::try_from(t.to_nanos()).ok())
                    .unwrap_or(now);
                w.write(topics::ODOM, &odom, now, src)?;
            }
        }
        while let Ok(Some((imu, info))) = imu_sub.take() {
            let now = ros.now_ns();
            safety.note_input(SafetyInput::Imu, now);
            if let Some(w) = writer.as_mut() {
                let src = info
                    .source_timestamp()
                    .and_then(|t| u64::try_from(t.to_nanos()).ok())
                    .unwrap_or(now);
                w.write(topics::IMU, &imu, now, src)?;
            }
        }
        while let Ok(Some((path, _))) = path_sub.take() {
            let points: Vec<[f64; 2]> = path
                .poses
                .iter()
                .map(|q| [q.pose.position.x, q.pose.position.y])
                .collect();
            if let Err(e) = set_route(&mut expert, &points, &ros, &mut writer) {
                errors.error(&ros, e.to_string(), ros.now_ns());
            }
        }
        let now = ros.now_ns();
        if let Some(changed) = live.changed() {
            match safety.set_settings(changed.safety.clone()) {
                Ok(()) => ros.log(
                    LogLevel::Info,
                    &format!(
                        "{node_name}: safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
                        changed.safety.max_v_m_s, changed.safety.max_omega_rad_s
                    ),
                ),
                Err(e) => errors.error(&ros, format!("{node_name}: new safety settings: {e}"), now),
            }
        }
        if !lifecycle.is_active() {
            let values = vec![("config".to_owned(), p.config.clone())];
            lifecycle.report_inactive(&mut diagnostics, now, values);
            next_tick_ns = now + period_ns;
            continue;
        }
        if now < next_tick_ns {
            continue;
        }
        diagnostics.count("tick");
        next_tick_ns = (next_tick_ns + period_ns).max(now + 1);
        let (proposed, solver) = match state {
            Some(s) => {
                let out = expert.step(&s, now);
                (
                    VelocityCommand::new(out.v_m_s, out.omega_rad_s),
                    Some(out.status),
                )
            }
            None => (VelocityCommand::ZERO, None),
        };
        match solver {
            // A failed solve brakes: say so, with the solver's reason, where people look.
            Some(
                st @ NmpcStatus::Braking(BrakeReason::Solver(_) | BrakeReason::NonFiniteState),
            ) => {
                solve_failures += 1;
                errors.warn(&ros, format!("{node_name}: {st}"), now);
            }
            Some(NmpcStatus::Braking(BrakeReason::NoReference)) => errors.warn(
                &ros,
                format!(
                    "{node_name}: no waypoints yet (send a nav_msgs/Path on /phantom/waypoints)"
                ),
                now,
            ),
            Some(_) => {}
            None => errors.warn(&ros, format!("{node_name}: no odometry yet"), now),
        }
        let (cmd, safety_status) = safety.filter(proposed, now);
        if safety_status.is_zeroed() {
            errors.warn_as(
                &ros,
                "zeroed",
                format!("{node_name}: command {safety_status}"),
                now,
            );
        }
        if diagnostics.due(now) {
            let failed = solve_failures - failures_reported;
            failures_reported = solve_failures;
            let solver_text = solver.map_or_else(|| "no odometry".to_owned(), |s| s.to_string());
            let (level, message) = if failed > 0 {
                (
                    Level::Error,
                    format!("{failed} solves failed in the last second: {solver_text}"),
                )
            } else if safety_status.is_zeroed() {
                (Level::Warn, format!("holding still: {safety_status}"))
            } else {
                (Level::Ok, solver_text.clone())
            };
            let values = vec![
                ("config".to_owned(), p.config.clone()),
                ("solver".to_owned(), solver_text),
                ("solve_failures".to_owned(), solve_failures.to_string()),
                ("safety".to_owned(), safety_status.to_string()),
                (
                    "odom_age_s".to_owned(),
                    age_text(safety.input_age_ns(SafetyInput::Odom, now)),
                ),
            ];
            diagnostics.publish(now, level, message, values);
        }
        let status = serde_json::json!({
            "t_ns": now,
            "cmd": [cmd.v_m_s, cmd.omega_rad_s],
            "solver": solver.map(|s| s.to_string()),
            "solve_failures": solve_failures,
            "safety": safety_status.to_string(),
        });
        let _ = status_pub.publish(StringMsg {
            data: status.to_string(),
        });
        if let Err(e) = cmd_pub.publish(cmd, now) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            errors.error(&ros, e.to_string(), now);
        }
        if let Some(w) = writer.as_mut() {
            let twist = Twist::planar(cmd.v_m_s, cmd.omega_rad_s);
            w.write(topics::CMD_VEL, &twist, now, now)?;
        }
    }
    safety.stop();
    if lifecycle.is_active() {
        cmd_pub.publish_zero(&ros)?;
    }
    if let Some(w) = writer {
        let report = w.finish()?;
        ros.log(
            LogLevel::Info,
            &format!("demonstration written: {report:?}"),
        );
    }
    Ok(())
}
