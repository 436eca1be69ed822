//! The `nmpc_expert` node: drives the robot with the NMPC along waypoints and records the
//! demonstration. Waypoints come from the `waypoints` parameter (list of [x, y] in `odom`) or a
//! nav_msgs/Path on `/phantom/waypoints` (which replaces them), as the `waypoint` node takes
//! them. It publishes `/cmd_vel` at the configuration's `dt_s` and `/phantom/reference` (Path)
//! when the route changes, and, with `output` set, records `/dlio/odom_node/odom`,
//! `/bno055/imu`, `/cmd_vel`, `/phantom/reference` and `/phantom/episode` (expert and
//! configuration id) in exactly the format `phantom sim` writes.
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{anyhow, Context as _, Result};
use phantom_bag::{BagWriter, WriterSettings};
use phantom_core::expert::{BrakeReason, NmpcExpertParams, NmpcSettings, NmpcStatus};
use phantom_core::route::RouteUpdate;
use phantom_core::safety::{SafetyInput, SafetySettings};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Path, StringMsg, Twist};
use phantom_pipelines::nmpc_expert::{path_points, NmpcCycle, NmpcExpertPipeline};
use ros2_client::ros2::LogLevel;
use ros2_client::Publisher;
use serde::Deserialize;

use crate::dds::{reliable_qos, RosNode};
use crate::demo_format::{self, topics};
use crate::diagnostics::{age_text, Level};
use crate::node_loop::{
    self, Cadence, CatchUp, Cx, Input, LoopSettings, Msg, Received, Served, Taken,
};
use crate::ros_params::{ServedParams, SAFETY_RUNTIME};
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
#[allow(missing_debug_implementations)] // ros2_client::Publisher is not Debug
struct Demo {
    writer: Option<BagWriter>,
    episode: usize,
    config: String,
    reference: Publisher<Path>,
}

impl Demo {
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

    /// An input as received `at` (its source time as the bag's publish time).
    fn input<M: phantom_msgs::RosMessage>(
        &mut self,
        topic: &str,
        m: &M,
        at: Received,
    ) -> Result<()> {
        if let Some(w) = self.writer.as_mut() {
            w.write(topic, m, at.recv_ns, at.source_ns.unwrap_or(at.recv_ns))?;
        }
        Ok(())
    }
}

/// The NMPC expert as the loop serves it: `/phantom/status`, the demonstration it records
/// (a hook of the node, kept over the pipeline's rebuilds) and what its status reports.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct NmpcNode {
    p: NmpcNodeParams,
    settings: NmpcSettings,
    status: Publisher<StringMsg>,
    demo: Demo,
    /// The solve failures the last diagnostics reported.
    failures_reported: u64,
}

impl Served for NmpcNode {
    type Pipeline = NmpcExpertPipeline;
    type Params = NmpcNodeParams;

    fn inputs(&self) -> Vec<Input> {
        crate::node_loop::pipeline_inputs::<NmpcExpertPipeline>()
    }

    /// Odometry, IMU and routes to the pipeline, the inputs recorded into the demo.
    fn take(
        &mut self,
        pipeline: &mut NmpcExpertPipeline,
        msg: Msg<'_>,
        at: Received,
        cx: &mut Cx<'_>,
    ) -> Result<Taken> {
        match msg {
            Msg::Odom(odom) => {
                cx.diagnostics.count("odom");
                pipeline.on_odom(odom, at.recv_ns);
                self.demo.input(topics::ODOM, odom, at)?;
            }
            Msg::Imu(imu) => {
                pipeline.on_imu(imu, at.recv_ns);
                self.demo.input(topics::IMU, imu, at)?;
            }
            Msg::Path(path) => {
                // A route republished unchanged (as planners do) is no new route, nor a new
                // episode, and leaves the solver as it was.
                let result = match pipeline.set_path(path) {
                    Ok(RouteUpdate::Unchanged) => Ok(()),
                    Ok(RouteUpdate::Replaced) => self.demo.new_route(&path_points(path), cx.ros),
                    Err(e) => Err(anyhow!("waypoints: {e}")),
                };
                if let Err(e) = result {
                    return Ok(Taken::Refused(e.to_string()));
                }
            }
            _ => {}
        }
        Ok(Taken::Taken)
    }

    fn cadence(&self, _: &NmpcExpertPipeline) -> Cadence {
        Cadence::Timer {
            period_ns: (self.settings.dt_s * 1e9) as u64,
            catch_up: CatchUp::Once,
            on_ready: false,
        }
    }

    /// One tick at `now`: the command, `/diagnostics`, `/phantom/status` and the demo.
    fn tick(&mut self, pipeline: &mut NmpcExpertPipeline, now: u64, cx: &mut Cx<'_>) -> Result<()> {
        cx.diagnostics.count("tick");
        let started = Instant::now();
        let cycle = pipeline.tick(now);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        warn(&cycle, cx, now);
        if cx.diagnostics.due(now) {
            self.diagnose(&cycle, pipeline, cx, now);
        }
        let _ = self.status.publish(StringMsg {
            data: cycle.status_at(now, Some(compute_ms)).to_json(),
        });
        cx.command(cycle.tick.cmd, now);
        if let Some(w) = self.demo.writer.as_mut() {
            let twist = Twist::planar(cycle.tick.cmd.v_m_s, cycle.tick.cmd.omega_rad_s);
            w.write(topics::CMD_VEL, &twist, now, now)?;
        }
        Ok(())
    }

    /// New runtime parameters (the safety limits).
    fn apply(
        &mut self,
        pipeline: &mut NmpcExpertPipeline,
        changed: &NmpcNodeParams,
    ) -> Result<String, String> {
        pipeline
            .set_safety(changed.safety.clone())
            .map_err(|e| format!("new safety settings: {e}"))?;
        Ok(format!(
            "safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
            changed.safety.max_v_m_s, changed.safety.max_omega_rad_s
        ))
    }

    fn inactive_values(&self) -> Vec<(String, String)> {
        vec![("config".to_owned(), self.p.config.clone())]
    }

    /// The configured waypoints as the first route (and episode), and the start-up lines.
    fn started(&mut self, _state: &str, cx: &mut Cx<'_>) -> Result<Vec<String>> {
        if !self.p.waypoints.is_empty() {
            self.demo.new_route(&self.p.waypoints, cx.ros)?;
        }
        Ok(start_lines(&self.p, &self.settings, cx.ros))
    }

    fn stop(&mut self, pipeline: &mut NmpcExpertPipeline) {
        pipeline.stop();
    }

    /// The demonstration bag finished.
    fn finish(&mut self, _: Option<&NmpcExpertPipeline>, ros: &RosNode) -> Result<()> {
        if let Some(w) = self.demo.writer.take() {
            let report = w.finish()?;
            ros.log(
                LogLevel::Info,
                &format!("demonstration written: {report:?}"),
            );
        }
        Ok(())
    }
}

/// Runs `nmpc_expert` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let (p, node_name) = configure(&args)?;
    // A bad configuration fails `ros2 run` at once, naming itself.
    let settings = pipeline_of(&p, &node_name)?.settings().clone();
    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &NmpcNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let mut make = |changed: Option<&NmpcNodeParams>| -> Result<NmpcExpertPipeline> {
        let mut pipeline = pipeline_of(&p, &node_name)?;
        if let Some(c) = changed {
            pipeline.set_safety(c.safety.clone())?;
        }
        Ok(pipeline)
    };
    let loop_settings = LoopSettings {
        node: node_name.clone(),
        cmd_vel: Some((p.stamped_cmd_vel, p.base_frame.clone())),
        diagnostics: true,
        autostart: params::node_level("nmpc_expert", &args)?.autostart,
    };
    node_loop::serve(&mut make, &p, served, &loop_settings, &args, |ros| {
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
        Ok(NmpcNode {
            status: ros
                .publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable_qos(10))?,
            demo: Demo {
                writer,
                episode: 0,
                config: p.config.clone(),
                reference,
            },
            settings,
            p: p.clone(),
            failures_reported: 0,
        })
    })
}

/// The start-up log line, and what was taken from the twin.
fn start_lines(p: &NmpcNodeParams, settings: &NmpcSettings, ros: &RosNode) -> Vec<String> {
    let mut lines = vec![format!(
        "nmpc_expert: config {} (dt {} s, N {}), domain {}",
        p.config, settings.dt_s, settings.horizon, ros.domain_id
    )];
    if p.model_from_twin {
        // Say what was taken from the twin: a calibration that does not reach the
        // prediction is the failure issue 18 found.
        let m = &settings.model;
        lines.push(format!(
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
        ));
    }
    lines
}

/// The log lines of a tick that braked or was zeroed.
fn warn(cycle: &NmpcCycle, cx: &mut Cx<'_>, now: u64) {
    let (node, ros) = (cx.node, cx.ros);
    match cycle.solver {
        // A failed solve brakes: say so, with the solver's reason, where people look.
        Some(st) if cycle.solve_failed() => cx.errors.warn(ros, format!("{node}: {st}"), now),
        Some(NmpcStatus::Braking(BrakeReason::NoReference)) => cx.errors.warn(
            ros,
            format!("{node}: no waypoints yet (send a nav_msgs/Path on /phantom/waypoints)"),
            now,
        ),
        Some(_) => {}
        None => cx.errors.warn(ros, format!("{node}: no odometry yet"), now),
    }
    if cycle.tick.status.is_zeroed() {
        cx.errors.warn_as(
            ros,
            "zeroed",
            format!("{node}: command {}", cycle.tick.status),
            now,
        );
    }
}

impl NmpcNode {
    /// `/diagnostics` for a tick.
    fn diagnose(
        &mut self,
        cycle: &NmpcCycle,
        pipeline: &NmpcExpertPipeline,
        cx: &mut Cx<'_>,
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
            ("config".to_owned(), self.p.config.clone()),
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
        cx.diagnostics.publish(now, level, message, values);
    }
}
