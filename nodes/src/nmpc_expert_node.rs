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
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context as _, Result};
use phantom_bag::{BagWriter, WriterSettings};
use phantom_core::expert::{BrakeReason, NmpcExpertParams, NmpcSettings, NmpcStatus};
use phantom_core::route::RouteUpdate;
use phantom_core::safety::{SafetyInput, SafetySettings};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, Path, StringMsg, Twist};
use phantom_pipelines::nmpc_expert::{path_points, NmpcCycle, NmpcExpertPipeline};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use ros2_client::{MessageInfo, Publisher, Subscription};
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

/// The NMPC configuration `p` selects, with the twin's effects when `model_from_twin`.
fn expert_settings(p: &NmpcNodeParams, node_name: &str) -> Result<NmpcSettings> {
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
    expert_params
        .selected()
        .cloned()
        .ok_or_else(|| anyhow!("no configuration {}", p.config))
}

/// `nmpc_expert`'s parameters (its layers, module `params`) and the node's name.
pub fn configure(args: &RosArgs) -> Result<(NmpcNodeParams, String)> {
    let node_name = args
        .node_name
        .clone()
        .unwrap_or_else(|| "nmpc_expert".to_owned());
    let p: NmpcNodeParams = params::load("nmpc_expert", args)?;
    Ok((p, node_name))
}

/// The node's pipeline for `p`: the selected configuration, the safety filter and the
/// configured waypoints (what the live node and its replay start from).
pub fn pipeline_of(p: &NmpcNodeParams, node_name: &str) -> Result<NmpcExpertPipeline> {
    let settings = expert_settings(p, node_name)?;
    let mut pipeline = NmpcExpertPipeline::new(&settings, p.safety.clone())?;
    if !p.waypoints.is_empty() {
        pipeline
            .set_waypoints(&p.waypoints)
            .map_err(|e| anyhow!("waypoints: {e}"))?;
    }
    Ok(pipeline)
}

/// The demonstration bag (`output`), its episodes and the reference published with them.
struct Demo<'a> {
    writer: Option<BagWriter>,
    episode: usize,
    config: &'a str,
    reference: Publisher<Path>,
}

impl Demo<'_> {
    /// A new route (`points`, taken at `now`): published as the reference and recorded as a
    /// new episode.
    fn new_route(&mut self, points: &[[f64; 2]], ros: &RosNode) -> Result<()> {
        let now = ros.now_ns();
        let path = demo_format::reference_msg(points, now);
        let _ = self.reference.publish(path.clone());
        if let Some(w) = self.writer.as_mut() {
            let info = serde_json::json!({"expert": "nmpc", "config": self.config, "episode": self.episode, "source": "nmpc_expert"});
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
        self.episode += 1;
        ros.log(
            LogLevel::Info,
            &format!("route of {} waypoints ({})", points.len(), self.config),
        );
        Ok(())
    }

    /// An input as received at `now` (its source time as the bag's publish time).
    fn input<M: phantom_msgs::RosMessage>(
        &mut self,
        topic: &str,
        m: &M,
        info: &MessageInfo,
        now: u64,
    ) -> Result<()> {
        if let Some(w) = self.writer.as_mut() {
            let src = info
                .source_timestamp()
                .and_then(|t| u64::try_from(t.to_nanos()).ok())
                .unwrap_or(now);
            w.write(topic, m, now, src)?;
        }
        Ok(())
    }
}

/// The node's DDS ends.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct Io {
    odom: Subscription<Odometry>,
    imu: Subscription<Imu>,
    path: Subscription<Path>,
    cmd: CmdVelPublisher,
    status: Publisher<StringMsg>,
    poll: Poll,
    events: Events,
}

impl Io {
    fn new(ros: &mut RosNode, p: &NmpcNodeParams, args: &RosArgs) -> Result<Self> {
        let mut io = Self {
            odom: ros.subscribe::<Odometry>(&args.remap(topics::ODOM), &sensor_qos())?,
            imu: ros.subscribe::<Imu>(&args.remap(topics::IMU), &sensor_qos())?,
            path: ros.subscribe::<Path>(&args.remap("/phantom/waypoints"), &reliable_qos(5))?,
            cmd: CmdVelPublisher::new(
                ros,
                &args.remap(topics::CMD_VEL),
                p.stamped_cmd_vel,
                &p.base_frame,
            )?,
            status: ros
                .publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?,
            poll: Poll::new()?,
            events: Events::with_capacity(16),
        };
        let registry = io.poll.registry();
        registry.register(&mut io.odom, Token(0), Interest::READABLE)?;
        registry.register(&mut io.imu, Token(1), Interest::READABLE)?;
        registry.register(&mut io.path, Token(2), Interest::READABLE)?;
        Ok(io)
    }

    /// Hands odometry, IMU and routes to `pipeline`, recording the inputs into the demo.
    fn drain(
        &mut self,
        pipeline: &mut NmpcExpertPipeline,
        demo: &mut Demo<'_>,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
        errors: &mut ThrottledLog,
    ) -> Result<()> {
        while let Ok(Some((odom, info))) = self.odom.take() {
            let now = ros.now_ns();
            diagnostics.count("odom");
            pipeline.on_odom(&odom, now);
            demo.input(topics::ODOM, &odom, &info, now)?;
        }
        while let Ok(Some((imu, info))) = self.imu.take() {
            let now = ros.now_ns();
            pipeline.on_imu(&imu, now);
            demo.input(topics::IMU, &imu, &info, now)?;
        }
        while let Ok(Some((path, _))) = self.path.take() {
            // A route republished unchanged (as planners do) is no new route, nor a new
            // episode, and leaves the solver as it was.
            let result = match pipeline.set_path(&path) {
                Ok(RouteUpdate::Unchanged) => Ok(()),
                Ok(RouteUpdate::Replaced) => demo.new_route(&path_points(&path), ros),
                Err(e) => Err(anyhow!("waypoints: {e}")),
            };
            if let Err(e) = result {
                errors.error(ros, e.to_string(), ros.now_ns());
            }
        }
        Ok(())
    }
}

/// Runs `nmpc_expert` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let (p, node_name) = configure(&args)?;
    let mut pipeline = pipeline_of(&p, &node_name)?;
    let settings = pipeline.settings().clone();
    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &NmpcNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let (options, mut live) = ros_params::node_options(&p, served);
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let mut io = Io::new(&mut ros, &p, &args)?;
    let reference = ros.publisher::<Path>(&args.remap(topics::REFERENCE), &reliable_qos(1))?;
    let writer = if p.output.is_empty() {
        None
    } else {
        let path = PathBuf::from(p.output.replace("{stamp}", &ros.now_ns().to_string()));
        let mut w = BagWriter::create(&path, WriterSettings::default())
            .with_context(|| format!("creating {}", path.display()))?;
        demo_format::add_topics(&mut w)?;
        Some(w)
    };
    let mut demo = Demo {
        writer,
        episode: 0,
        config: &p.config,
        reference,
    };
    // Managed: the expert and the demonstration bag are made at start (a bad configuration
    // fails `ros2 run` at once); the lifecycle gates the commands, so a lifecycle manager can
    // hand the robot between this node and another driver.
    let mut lifecycle = LifecycleServer::new(&mut ros, &args)?;
    if params::node_level("nmpc_expert", &args)?.autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| on_transition(c, &io.cmd, &ros))?;
    }
    let term = shutdown_flag()?;
    if !p.waypoints.is_empty() {
        demo.new_route(&p.waypoints, &ros)?;
    }
    log_start(&p, &settings, &ros);
    let mut ticker = Ticker {
        node: node_name.clone(),
        config: p.config.clone(),
        period_ns: (settings.dt_s * 1e9) as u64,
        next_ns: 0,
        errors: ThrottledLog::default(),
        failures_reported: 0,
    };
    ticker.next_ns = ros.now_ns() + ticker.period_ns;
    while !term.load(Ordering::Relaxed) {
        let wait =
            Duration::from_nanos(ticker.next_ns.saturating_sub(ros.now_ns()).min(50_000_000));
        if let Err(e) = io.poll.poll(&mut io.events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        lifecycle.serve(&ros, &mut |c: Callback| on_transition(c, &io.cmd, &ros));
        io.drain(
            &mut pipeline,
            &mut demo,
            &ros,
            &mut diagnostics,
            &mut ticker.errors,
        )?;
        let now = ros.now_ns();
        if let Some(changed) = live.changed() {
            ticker.apply(&mut pipeline, &changed, &ros, now);
        }
        if !lifecycle.is_active() {
            let values = vec![("config".to_owned(), p.config.clone())];
            lifecycle.report_inactive(&mut diagnostics, now, values);
            ticker.next_ns = now + ticker.period_ns;
            continue;
        }
        if now < ticker.next_ns {
            continue;
        }
        ticker.tick(&mut pipeline, now, &io, &mut demo, &ros, &mut diagnostics)?;
    }
    pipeline.stop();
    if lifecycle.is_active() {
        io.cmd.stop(&ros, &node_name)?;
    } else {
        // Another node may be driving: an inactive node's zero would fight it.
        ros.log(
            LogLevel::Info,
            &format!("{node_name}: stopped ({})", lifecycle.state_label()),
        );
    }
    if let Some(w) = demo.writer {
        let report = w.finish()?;
        ros.log(
            LogLevel::Info,
            &format!("demonstration written: {report:?}"),
        );
    }
    Ok(())
}

/// A lifecycle transition: leaving `active` publishes a zero command (the node that takes
/// over starts from rest).
fn on_transition(c: Callback, cmd: &CmdVelPublisher, ros: &RosNode) -> Outcome {
    match c {
        Callback::Deactivate | Callback::Shutdown(Primary::Active) => match cmd.publish_zero(ros) {
            Ok(()) => Outcome::Success,
            Err(e) => Outcome::Error(e.to_string()),
        },
        _ => Outcome::Success,
    }
}

/// The start-up log line, and what was taken from the twin.
fn log_start(p: &NmpcNodeParams, settings: &NmpcSettings, ros: &RosNode) {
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
}

/// The control ticks of the active node.
#[derive(Debug)]
struct Ticker {
    node: String,
    config: String,
    period_ns: u64,
    /// The next tick, ns.
    next_ns: u64,
    errors: ThrottledLog,
    /// The solve failures the last diagnostics reported.
    failures_reported: u64,
}

impl Ticker {
    /// New runtime parameters (the safety limits).
    fn apply(
        &mut self,
        pipeline: &mut NmpcExpertPipeline,
        changed: &NmpcNodeParams,
        ros: &RosNode,
        now: u64,
    ) {
        match pipeline.set_safety(changed.safety.clone()) {
            Ok(()) => ros.log(
                LogLevel::Info,
                &format!(
                    "{}: safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
                    self.node, changed.safety.max_v_m_s, changed.safety.max_omega_rad_s
                ),
            ),
            Err(e) => {
                self.errors
                    .error(ros, format!("{}: new safety settings: {e}", self.node), now)
            }
        }
    }

    /// One tick at `now`: the command, `/diagnostics`, `/phantom/status` and the demo.
    fn tick(
        &mut self,
        pipeline: &mut NmpcExpertPipeline,
        now: u64,
        io: &Io,
        demo: &mut Demo<'_>,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
    ) -> Result<()> {
        diagnostics.count("tick");
        self.next_ns = (self.next_ns + self.period_ns).max(now + 1);
        let started = Instant::now();
        let cycle = pipeline.tick(now);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        self.warn(&cycle, ros, now);
        if diagnostics.due(now) {
            self.diagnose(&cycle, pipeline, diagnostics, now);
        }
        let _ = io.status.publish(StringMsg {
            data: cycle.status_at(now, Some(compute_ms)).to_json(),
        });
        if let Err(e) = io.cmd.publish(cycle.tick.cmd, now) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            self.errors.error(ros, e.to_string(), now);
        }
        if let Some(w) = demo.writer.as_mut() {
            let twist = Twist::planar(cycle.tick.cmd.v_m_s, cycle.tick.cmd.omega_rad_s);
            w.write(topics::CMD_VEL, &twist, now, now)?;
        }
        Ok(())
    }

    /// The log lines of a tick that braked or was zeroed.
    fn warn(&mut self, cycle: &NmpcCycle, ros: &RosNode, now: u64) {
        let node = &self.node;
        match cycle.solver {
            // A failed solve brakes: say so, with the solver's reason, where people look.
            Some(st) if cycle.solve_failed() => self.errors.warn(ros, format!("{node}: {st}"), now),
            Some(NmpcStatus::Braking(BrakeReason::NoReference)) => self.errors.warn(
                ros,
                format!("{node}: no waypoints yet (send a nav_msgs/Path on /phantom/waypoints)"),
                now,
            ),
            Some(_) => {}
            None => self
                .errors
                .warn(ros, format!("{node}: no odometry yet"), now),
        }
        if cycle.tick.status.is_zeroed() {
            self.errors.warn_as(
                ros,
                "zeroed",
                format!("{node}: command {}", cycle.tick.status),
                now,
            );
        }
    }

    /// `/diagnostics` for a tick.
    fn diagnose(
        &mut self,
        cycle: &NmpcCycle,
        pipeline: &NmpcExpertPipeline,
        diagnostics: &mut Diagnostics,
        now: u64,
    ) {
        let failed = cycle.solve_failures - self.failures_reported;
        self.failures_reported = cycle.solve_failures;
        let solver_text = cycle
            .solver
            .map_or_else(|| "no odometry".to_owned(), |s| s.to_string());
        let (level, message) = if failed > 0 {
            (
                Level::Error,
                format!("{failed} solves failed in the last second: {solver_text}"),
            )
        } else if cycle.tick.status.is_zeroed() {
            (Level::Warn, format!("holding still: {}", cycle.tick.status))
        } else {
            (Level::Ok, solver_text.clone())
        };
        let values = vec![
            ("config".to_owned(), self.config.clone()),
            ("solver".to_owned(), solver_text),
            (
                "solve_failures".to_owned(),
                cycle.solve_failures.to_string(),
            ),
            ("safety".to_owned(), cycle.tick.status.to_string()),
            (
                "odom_age_s".to_owned(),
                age_text(pipeline.safety().input_age_ns(SafetyInput::Odom, now)),
            ),
        ];
        diagnostics.publish(now, level, message, values);
    }
}
