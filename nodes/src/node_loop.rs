//! The grid nodes' loop (`under_canopy`, `row_change`, `field`): Livox cloud + IMU + odometry
//! in, a control tick at the model's rate, `/cmd_vel`, `/phantom/grid`,
//! `/phantom/diagnostics`, `/phantom/status` and `/diagnostics` out, live parameter changes,
//! and a zero command on SIGINT/SIGTERM. The pipeline behind it is a [`ServedPipeline`]; the
//! field node's also takes `/phantom/resume` (std_msgs/String, a person's note) to continue
//! after a wait.
//!
//! The node is managed ([`crate::lifecycle`]): `configure` builds the pipeline (loads the
//! models), `activate` starts the control ticks, `deactivate` sends the zero command and stops
//! them, `cleanup` drops the pipeline, `shutdown` finalizes. Only an active node publishes
//! commands, the grid and its per-cycle status; an inactive one keeps taking its inputs (its
//! grid stays current), an unconfigured one discards them; each says its state on
//! `/diagnostics`. Activating a pipeline that has driven before builds it again, so a robot
//! handed back to this node starts from a stop with no memory of the last run.
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use ros2_client::Publisher;
use ros2_client::Subscription;

use anyhow::{anyhow, Context as _, Result};
use phantom_core::field_mission::MissionEvent;
use phantom_core::safety::SafetyInput;
use phantom_msgs::{
    Float32MultiArray, Imu, MultiArrayDimension, MultiArrayLayout, OccupancyGrid, Odometry,
    PointCloud2, StringMsg,
};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use serde::{de::DeserializeOwned, Serialize};

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::diagnostics::{age_text, Diagnostics, Level};
use crate::field_node::{event_text, field_diagnostics};
use crate::lifecycle::Callback;
use crate::lifecycle_server::LifecycleServer;
use crate::lifecycle_slot::{Make, PipelineSlot};
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_args::RosArgs;
use crate::ros_params::{self, LiveParams, ServedParams};
use phantom_pipelines::NodePipeline;

/// Builds a served pipeline, with the parameters changed while running applied, and checks
/// its control rate (what a grid node's `make` wraps its constructor in).
pub fn built<P: ServedPipeline>(mut p: P, changed: Option<&P::Params>) -> Result<P> {
    if let Some(changed) = changed {
        p.apply(changed)
            .map_err(|e| anyhow!("the parameters changed while running: {e}"))?;
    }
    let rate_hz = f64::from(p.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }
    Ok(p)
}

/// A pipeline the node loop can serve: its parameters and how it takes new ones.
pub trait ServedPipeline: NodePipeline {
    /// The node's parameters (served on the parameter services).
    type Params: Serialize + DeserializeOwned + Clone + Send + 'static;
    /// Whether the node takes `/phantom/resume`.
    const RESUMABLE: bool = false;
    /// New parameters while running; what to log.
    fn apply(&mut self, p: &Self::Params) -> Result<String, String>;
}

/// How the loop runs: what the node's parameters say about its outputs.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// The node's name.
    pub node: String,
    /// `geometry_msgs/TwistStamped` instead of `Twist`.
    pub stamped_cmd_vel: bool,
    /// Frame of the command and the grid.
    pub base_frame: String,
    /// Publish the grid after each cloud.
    pub publish_grid: bool,
    /// Tick on each cloud instead of the timer.
    pub tick_on_cloud: bool,
    /// Extra `/diagnostics` values that do not change (model folders).
    pub fixed_diagnostics: Vec<(String, String)>,
    /// The start-up log line's description of the models.
    pub describe: String,
    /// Configure and activate at start (`autostart`, [`crate::params::NodeLevel`]).
    pub autostart: bool,
}

/// The labelled layout of `/phantom/diagnostics` (and the replay's copy of it).
pub fn diag_layout(latent_len: usize) -> MultiArrayLayout {
    let mut labels = vec![
        "compute_ms",
        "cloud_age_s",
        "imu_age_s",
        "odom_age_s",
        "policy_v_m_s",
        "policy_omega_rad_s",
        "cmd_v_m_s",
        "cmd_omega_rad_s",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    labels.extend((0..latent_len).map(|i| format!("latent_{i}")));
    let n = labels.len() as u32;
    MultiArrayLayout {
        dim: vec![MultiArrayDimension {
            label: labels.join(","),
            size: n,
            stride: n,
        }],
        data_offset: 0,
    }
}

/// Drains one subscription, handing each message to `take`; an undecodable message is logged.
macro_rules! drain {
    ($sub:expr, $name:expr, $ros:expr, $errors:expr, |$msg:ident| $take:expr) => {
        loop {
            match $sub.take() {
                Ok(Some(($msg, _))) => $take,
                Ok(None) => break,
                Err(e) => {
                    $errors.error(
                        &$ros,
                        format!("{}: undecodable message: {e:?}", $name),
                        $ros.now_ns(),
                    );
                    break;
                }
            }
        }
    };
}

/// The node's DDS ends: its subscriptions, publishers and the poller over the inputs.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct Io {
    node: String,
    names: [String; 4],
    cloud: Subscription<PointCloud2>,
    imu: Subscription<Imu>,
    odom: Subscription<Odometry>,
    resume: Option<Subscription<StringMsg>>,
    cmd: CmdVelPublisher,
    grid: Publisher<OccupancyGrid>,
    diag: Publisher<Float32MultiArray>,
    status: Publisher<StringMsg>,
    poll: Poll,
    events: Events,
}

impl Io {
    fn new(
        ros: &mut RosNode,
        settings: &LoopSettings,
        args: &RosArgs,
        resumable: bool,
    ) -> Result<Self> {
        let sensor = sensor_qos();
        let reliable = reliable_qos(10);
        let names = [
            args.remap("/livox/lidar"),
            args.remap("/bno055/imu"),
            args.remap("/dlio/odom_node/odom"),
            args.remap("/phantom/resume"),
        ];
        let mut io = Self {
            cloud: ros.subscribe::<PointCloud2>(&names[0], &sensor)?,
            imu: ros.subscribe::<Imu>(&names[1], &sensor)?,
            odom: ros.subscribe::<Odometry>(&names[2], &sensor)?,
            resume: if resumable {
                Some(ros.subscribe::<StringMsg>(&names[3], &reliable)?)
            } else {
                None
            },
            cmd: CmdVelPublisher::new(
                ros,
                &args.remap("/cmd_vel"),
                settings.stamped_cmd_vel,
                &settings.base_frame,
            )?,
            grid: ros.publisher::<OccupancyGrid>(&args.remap("/phantom/grid"), &reliable_qos(1))?,
            diag: ros
                .publisher::<Float32MultiArray>(&args.remap("/phantom/diagnostics"), &reliable)?,
            status: ros.publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable)?,
            poll: Poll::new().context("creating the poller")?,
            events: Events::with_capacity(16),
            node: settings.node.clone(),
            names,
        };
        let registry = io.poll.registry();
        registry.register(&mut io.cloud, Token(0), Interest::READABLE)?;
        registry.register(&mut io.imu, Token(1), Interest::READABLE)?;
        registry.register(&mut io.odom, Token(2), Interest::READABLE)?;
        if let Some(sub) = &mut io.resume {
            registry.register(sub, Token(3), Interest::READABLE)?;
        }
        Ok(io)
    }

    /// Waits for an input, at most `wait`.
    fn wait(&mut self, wait: Duration) -> Result<()> {
        match self.poll.poll(&mut self.events, Some(wait)) {
            Err(e) if e.kind() != std::io::ErrorKind::Interrupted => {
                Err(e).context("polling subscriptions")
            }
            _ => Ok(()),
        }
    }

    /// Hands every received input to `pipeline` (or drops it when there is none: the node is
    /// unconfigured); whether a cloud arrived.
    fn drain<P: ServedPipeline>(
        &mut self,
        pipeline: Option<&mut P>,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
        errors: &mut ThrottledLog,
    ) -> bool {
        let mut cloud_ready = false;
        let [cloud_name, imu_name, odom_name, resume_name] = &self.names;
        let Some(pipeline) = pipeline else {
            while let Ok(Some(_)) = self.cloud.take() {}
            while let Ok(Some(_)) = self.imu.take() {}
            while let Ok(Some(_)) = self.odom.take() {}
            if let Some(sub) = &mut self.resume {
                while let Ok(Some(_)) = sub.take() {}
            }
            return false;
        };
        drain!(self.cloud, cloud_name, ros, errors, |cloud| {
            let recv_ns = ros.now_ns();
            diagnostics.count("cloud");
            match pipeline.on_cloud(&cloud, recv_ns) {
                Ok(()) => cloud_ready = true,
                Err(e) => errors.error(ros, format!("{cloud_name}: {e}"), recv_ns),
            }
        });
        drain!(self.imu, imu_name, ros, errors, |imu| {
            let recv_ns = ros.now_ns();
            diagnostics.count("imu");
            if let Err(e) = pipeline.on_imu(&imu, recv_ns) {
                errors.error(ros, format!("{imu_name}: {e}"), recv_ns);
            }
        });
        drain!(self.odom, odom_name, ros, errors, |odom| {
            diagnostics.count("odom");
            pipeline.on_odom(&odom, ros.now_ns());
        });
        if let Some(sub) = &mut self.resume {
            drain!(sub, resume_name, ros, errors, |note| {
                let line = match pipeline.resume_at(ros.now_ns()) {
                    Some(events) => format!(
                        "{}: {} (note: {:?})",
                        self.node,
                        events.iter().map(event_text).collect::<Vec<_>>().join("; "),
                        note.data
                    ),
                    None => format!("{}: resume ignored: not waiting for a person", self.node),
                };
                ros.log(LogLevel::Info, &line);
            });
        }
        cloud_ready
    }

    /// Publishes the grid after a cloud, when the node publishes it.
    fn publish_grid<P: ServedPipeline>(
        &self,
        pipeline: &P,
        settings: &LoopSettings,
        msg: &mut OccupancyGrid,
    ) {
        if settings.publish_grid && pipeline.write_grid_msg(msg).is_ok() {
            msg.header.frame_id.clone_from(&settings.base_frame);
            let _ = self.grid.publish(msg.clone());
        }
    }
}

/// Serves the pipeline `make` builds until SIGINT/SIGTERM, with `params` on the parameter
/// services and the lifecycle services (module docs).
pub fn serve<P: ServedPipeline>(
    make: Make<'_, P, P::Params>,
    params: &P::Params,
    served: ServedParams<P::Params>,
    settings: &LoopSettings,
    args: &RosArgs,
) -> Result<()> {
    let node_name = &settings.node;
    let (options, mut live) = ros_params::node_options(params, served);
    let mut ros = RosNode::start_with(node_name, args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), node_name)?;
    let mut io = Io::new(&mut ros, settings, args, P::RESUMABLE)?;
    let mut lifecycle = LifecycleServer::new(&mut ros, args)?;
    let mut slot = PipelineSlot::new(make);
    if settings.autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| slot.on(c, Some(&io.cmd), &ros))?;
    }
    let term = shutdown_flag()?;
    ros.log(
        LogLevel::Info,
        &format!(
            "{node_name}: {}, domain {}, cmd_vel on {} ({}), {}",
            settings.describe,
            ros.domain_id,
            args.remap("/cmd_vel"),
            io.cmd.kind(),
            lifecycle.state_label()
        ),
    );
    let mut ticks = Ticks::default();
    while !term.load(Ordering::Relaxed) {
        let wait = ticks.wait(ros.now_ns(), lifecycle.is_active());
        io.wait(wait)?;
        lifecycle.serve(&ros, &mut |c: Callback| slot.on(c, Some(&io.cmd), &ros));
        let cloud_ready = io.drain(
            slot.pipeline.as_mut(),
            &ros,
            &mut diagnostics,
            &mut ticks.errors,
        );
        apply_changes(&mut slot, &mut live, node_name, &ros, &mut ticks.errors);
        let now_ns = ros.now_ns();
        match slot.pipeline.as_mut() {
            Some(pipeline) if lifecycle.is_active() => {
                if ticks.cycle(
                    pipeline,
                    now_ns,
                    cloud_ready,
                    settings,
                    &io,
                    &ros,
                    &mut diagnostics,
                ) {
                    slot.drove = true;
                }
            }
            _ => {
                ticks.next_ns = None;
                lifecycle.report_inactive(
                    &mut diagnostics,
                    now_ns,
                    settings.fixed_diagnostics.clone(),
                );
            }
        }
    }
    if lifecycle.is_active() {
        if let Some(p) = slot.pipeline.as_mut() {
            p.stop();
        }
        io.cmd.stop(&ros, node_name)
    } else {
        // Another node may be driving: an inactive node's zero would fight it.
        ros.log(
            LogLevel::Info,
            &format!("{node_name}: stopped ({})", lifecycle.state_label()),
        );
        Ok(())
    }
}

/// Live parameter changes: applied to the pipeline, and kept for a rebuilt one.
fn apply_changes<P: ServedPipeline>(
    slot: &mut PipelineSlot<'_, P, P::Params>,
    live: &mut LiveParams<P::Params>,
    name: &str,
    ros: &RosNode,
    errors: &mut ThrottledLog,
) {
    let Some(changed) = live.changed() else {
        return;
    };
    if let Some(pipeline) = slot.pipeline.as_mut() {
        match pipeline.apply(&changed) {
            Ok(line) => ros.log(LogLevel::Info, &format!("{name}: {line}")),
            Err(e) => errors.error(
                ros,
                format!("{name}: new safety settings: {e}"),
                ros.now_ns(),
            ),
        }
    }
    slot.changed = Some(changed);
}

/// The control ticks of an active node: the timer, the error counts and the grid message.
#[derive(Default)]
struct Ticks {
    /// The next timer tick, ns (`None` until the first active cycle).
    next_ns: Option<u64>,
    errors: ThrottledLog,
    policy_errors: u64,
    grid_msg: OccupancyGrid,
}

impl std::fmt::Debug for Ticks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ticks")
            .field("next_ns", &self.next_ns)
            .finish_non_exhaustive()
    }
}

impl Ticks {
    /// How long to wait for input at `now_ns`: to the next tick, at most 50 ms (the lifecycle
    /// services are answered between waits).
    fn wait(&self, now_ns: u64, active: bool) -> Duration {
        crate::node_common::input_wait(self.next_ns.filter(|_| active), now_ns)
    }

    /// One pass of an active node at `now_ns`: a tick when it is due (or on a cloud with
    /// `tick_on_cloud`), and the grid; whether it ticked.
    #[allow(clippy::too_many_arguments)]
    fn cycle<P: ServedPipeline>(
        &mut self,
        pipeline: &mut P,
        now_ns: u64,
        cloud_ready: bool,
        settings: &LoopSettings,
        io: &Io,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
    ) -> bool {
        let period_ns = (1e9 / f64::from(pipeline.control_rate_hz())) as u64;
        let next_ns = *self.next_ns.get_or_insert(now_ns + period_ns);
        let on_cloud = settings.tick_on_cloud && cloud_ready;
        if now_ns < next_ns && !on_cloud {
            if cloud_ready {
                io.publish_grid(pipeline, settings, &mut self.grid_msg);
            }
            return false;
        }
        self.tick(pipeline, now_ns, settings, io, ros, diagnostics);
        // The grid goes out after the command, off the latency path.
        if cloud_ready {
            io.publish_grid(pipeline, settings, &mut self.grid_msg);
        }
        self.next_ns = Some(if on_cloud {
            // Event-driven: the timer only guards staleness, one period after this cycle.
            now_ns + period_ns
        } else {
            crate::node_common::next_tick_ns(next_ns, now_ns, period_ns)
        });
        true
    }

    /// One control tick: the command, its log lines, `/diagnostics`, `/phantom/diagnostics`
    /// and `/phantom/status`.
    fn tick<P: ServedPipeline>(
        &mut self,
        pipeline: &mut P,
        now_ns: u64,
        settings: &LoopSettings,
        io: &Io,
        ros: &RosNode,
        diagnostics: &mut Diagnostics,
    ) {
        let node_name = &settings.node;
        let started = Instant::now();
        let mut served = pipeline.node_tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        let cycle = &served.cycle;
        diagnostics.count("tick");
        diagnostics.compute_ms(compute_ms);
        if let Some(e) = &served.error {
            self.policy_errors += 1;
            self.errors.error(ros, e.to_string(), now_ns);
        }
        for e in &served.events {
            let level = if matches!(e, MissionEvent::Intervention(_)) {
                LogLevel::Warn
            } else {
                LogLevel::Info
            };
            ros.log(level, &format!("{node_name}: {}", event_text(e)));
        }
        if cycle.status.is_zeroed() {
            self.errors.warn_as(
                ros,
                "zeroed",
                format!("{node_name}: command {}", cycle.status),
                now_ns,
            );
        }
        if let Err(e) = io.cmd.publish(cycle.cmd, now_ns) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            self.errors.error(ros, e.to_string(), now_ns);
        }
        if diagnostics.due(now_ns) {
            self.publish_status(pipeline, &served, now_ns, settings, diagnostics);
        }
        let _ = io
            .diag
            .publish(cycle_diagnostics(pipeline, &served, compute_ms, now_ns));
        served.status.compute_ms = Some(compute_ms);
        let _ = io.status.publish(StringMsg {
            data: served.status.to_json(),
        });
    }

    /// The node's `/diagnostics` status after a tick.
    fn publish_status<P: ServedPipeline>(
        &mut self,
        pipeline: &P,
        served: &phantom_pipelines::NodeTick,
        now_ns: u64,
        settings: &LoopSettings,
        diagnostics: &mut Diagnostics,
    ) {
        let cycle = &served.cycle;
        let safety = pipeline.safety();
        let (mut field_values, field_state) = served
            .status
            .field
            .as_ref()
            .map(field_diagnostics)
            .unwrap_or_default();
        let (level, message) = if self.policy_errors > 0 {
            (
                Level::Error,
                format!("{} policy steps failed", self.policy_errors),
            )
        } else if let Some(state) = field_state {
            state
        } else if cycle.status.is_zeroed() {
            (Level::Warn, format!("holding still: {}", cycle.status))
        } else {
            (Level::Ok, "driving".to_owned())
        };
        let mut values = settings.fixed_diagnostics.clone();
        values.extend([
            ("lifecycle".to_owned(), "active".to_owned()),
            (
                "control_rate_hz".to_owned(),
                format!("{}", pipeline.control_rate_hz()),
            ),
            ("safety".to_owned(), cycle.status.to_string()),
            ("cmd_v_m_s".to_owned(), format!("{:.3}", cycle.cmd.v_m_s)),
            (
                "cmd_omega_rad_s".to_owned(),
                format!("{:.3}", cycle.cmd.omega_rad_s),
            ),
            ("policy_errors".to_owned(), self.policy_errors.to_string()),
        ]);
        values.append(&mut field_values);
        values.extend(pipeline.extra_diagnostics());
        for input in SafetyInput::ALL {
            values.push((
                format!("{}_age_s", input.name()),
                age_text(safety.input_age_ns(input, now_ns)),
            ));
        }
        diagnostics.publish(now_ns, level, message, values);
        self.policy_errors = 0;
    }
}

/// `/phantom/diagnostics` of a tick ([`diag_layout`]).
fn cycle_diagnostics<P: ServedPipeline>(
    pipeline: &P,
    served: &phantom_pipelines::NodeTick,
    compute_ms: f64,
    now_ns: u64,
) -> Float32MultiArray {
    let cycle = &served.cycle;
    let age = |i| {
        pipeline
            .safety()
            .input_age_ns(i, now_ns)
            .map_or(f32::NAN, |a| a as f32 * 1e-9)
    };
    let (pv, pw) = cycle
        .policy
        .map_or((f32::NAN, f32::NAN), |o| (o.v_m_s, o.omega_rad_s));
    let mut data = vec![
        compute_ms as f32,
        age(SafetyInput::Cloud),
        age(SafetyInput::Imu),
        age(SafetyInput::Odom),
        pv,
        pw,
        cycle.cmd.v_m_s as f32,
        cycle.cmd.omega_rad_s as f32,
    ];
    data.extend_from_slice(pipeline.latent());
    Float32MultiArray {
        layout: diag_layout(pipeline.latent().len().max(1)),
        data,
    }
}
