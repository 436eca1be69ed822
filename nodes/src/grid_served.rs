//! The grid nodes (`under_canopy`, `row_change`, `field`) as the loop serves them
//! ([`crate::node_loop`]): Livox cloud + IMU + odometry in (and `/phantom/resume`, a person's
//! note, for the field node), a control tick at the model's rate (or on each cloud with
//! `tick_on_cloud`), `/cmd_vel`, `/phantom/grid`, `/phantom/diagnostics`, `/phantom/status`
//! and `/diagnostics` out. The pipeline behind it is a [`ServedPipeline`].
use std::time::Instant;

use anyhow::{anyhow, Result};
use phantom_core::field_mission::MissionEvent;
use phantom_core::safety::SafetyInput;
use phantom_msgs::{
    Float32MultiArray, MultiArrayDimension, MultiArrayLayout, OccupancyGrid, StringMsg,
};
use ros2_client::ros2::LogLevel;
use ros2_client::Publisher;
use serde::{de::DeserializeOwned, Serialize};

use crate::dds::{reliable_qos, RosNode};
use crate::diagnostics::{age_text, Level};
use crate::field_node::{event_text, field_diagnostics};
use crate::node_loop::{Cadence, CatchUp, Cx, Input, Msg, Received, Served, Taken};
use crate::ros_args::RosArgs;
use phantom_pipelines::{NodePipeline, NodeTick};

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

/// A grid pipeline the node loop can serve: its parameters and how it takes new ones.
pub trait ServedPipeline: NodePipeline {
    /// The node's parameters (served on the parameter services).
    type Params: Serialize + DeserializeOwned + Clone + Send + 'static;
    /// Whether the node takes `/phantom/resume`.
    const RESUMABLE: bool = false;
    /// New parameters while running; what to log.
    fn apply(&mut self, p: &Self::Params) -> Result<String, String>;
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

/// What a grid node is told about its outputs.
#[derive(Debug, Clone)]
pub struct GridOutputs {
    /// Frame of the grid.
    pub base_frame: String,
    /// Publish the grid after each cloud.
    pub publish_grid: bool,
    /// Tick on each cloud instead of the timer.
    pub tick_on_cloud: bool,
    /// Extra `/diagnostics` values that do not change (model folders).
    pub fixed_diagnostics: Vec<(String, String)>,
    /// The start-up log line's description of the models.
    pub describe: String,
}

/// A grid node: its publishers besides `/cmd_vel`, and the counts its status reports.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
pub struct GridNode<P> {
    outputs: GridOutputs,
    cmd_topic: String,
    /// The cloud's and the IMU's topics as subscribed (for error lines).
    input_topics: [String; 2],
    grid: Publisher<OccupancyGrid>,
    diag: Publisher<Float32MultiArray>,
    status: Publisher<StringMsg>,
    policy_errors: u64,
    grid_msg: OccupancyGrid,
    _pipeline: std::marker::PhantomData<fn(P)>,
}

impl<P: ServedPipeline> GridNode<P> {
    /// The node's publishers.
    pub fn new(ros: &mut RosNode, outputs: GridOutputs, args: &RosArgs) -> Result<Self> {
        let reliable = reliable_qos(10);
        Ok(Self {
            outputs,
            cmd_topic: args.remap("/cmd_vel"),
            input_topics: [
                args.remap(Input::Cloud.topic()),
                args.remap(Input::Imu.topic()),
            ],
            grid: ros.publisher::<OccupancyGrid>(&args.remap("/phantom/grid"), &reliable_qos(1))?,
            diag: ros
                .publisher::<Float32MultiArray>(&args.remap("/phantom/diagnostics"), &reliable)?,
            status: ros.publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable)?,
            policy_errors: 0,
            grid_msg: OccupancyGrid::default(),
            _pipeline: std::marker::PhantomData,
        })
    }

    /// The node's `/diagnostics` status after a tick.
    fn publish_status(&mut self, pipeline: &P, served: &NodeTick, now_ns: u64, cx: &mut Cx<'_>) {
        let cycle = &served.cycle;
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
        let mut values = self.outputs.fixed_diagnostics.clone();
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
                age_text(pipeline.safety().input_age_ns(input, now_ns)),
            ));
        }
        cx.diagnostics.publish(now_ns, level, message, values);
        self.policy_errors = 0;
    }
}

impl<P: ServedPipeline> Served for GridNode<P> {
    type Pipeline = P;
    type Params = P::Params;

    fn inputs(&self) -> Vec<Input> {
        let mut inputs = crate::node_loop::pipeline_inputs::<P>();
        if P::RESUMABLE {
            inputs.push(Input::Resume);
        }
        inputs
    }

    fn take(&mut self, p: &mut P, msg: Msg<'_>, at: Received, cx: &mut Cx<'_>) -> Result<Taken> {
        let recv_ns = at.recv_ns;
        let refused =
            |topic: &str, e: &dyn std::fmt::Display| Taken::Refused(format!("{topic}: {e}"));
        Ok(match msg {
            Msg::Cloud(cloud) => {
                cx.diagnostics.count("cloud");
                match p.on_cloud(cloud, recv_ns) {
                    Ok(()) => Taken::Ready,
                    Err(e) => refused(&self.input_topics[0], &e),
                }
            }
            Msg::Imu(imu) => {
                cx.diagnostics.count("imu");
                match p.on_imu(imu, recv_ns) {
                    Ok(()) => Taken::Taken,
                    Err(e) => refused(&self.input_topics[1], &e),
                }
            }
            Msg::Odom(odom) => {
                cx.diagnostics.count("odom");
                p.on_odom(odom, recv_ns);
                Taken::Taken
            }
            Msg::Resume(note) => {
                let line = match p.resume_at(recv_ns) {
                    Some(events) => format!(
                        "{}: {} (note: {:?})",
                        cx.node,
                        events.iter().map(event_text).collect::<Vec<_>>().join("; "),
                        note.data
                    ),
                    None => format!("{}: resume ignored: not waiting for a person", cx.node),
                };
                cx.ros.log(LogLevel::Info, &line);
                Taken::Taken
            }
            Msg::Path(_) | Msg::Goal(_) | Msg::Cmd(_) => Taken::Taken,
        })
    }

    fn cadence(&self, p: &P) -> Cadence {
        Cadence::Timer {
            period_ns: (1e9 / f64::from(p.control_rate_hz())) as u64,
            catch_up: CatchUp::Skip,
            on_ready: self.outputs.tick_on_cloud,
        }
    }

    /// One control tick: the command, its log lines, `/diagnostics`, `/phantom/diagnostics`
    /// and `/phantom/status`.
    fn tick(&mut self, pipeline: &mut P, now_ns: u64, cx: &mut Cx<'_>) -> Result<()> {
        let started = Instant::now();
        let mut served = pipeline.node_tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        let cycle = &served.cycle;
        cx.diagnostics.count("tick");
        cx.diagnostics.compute_ms(compute_ms);
        if let Some(e) = &served.error {
            self.policy_errors += 1;
            cx.errors.error(cx.ros, e.to_string(), now_ns);
        }
        for e in &served.events {
            let level = if matches!(e, MissionEvent::Intervention(_)) {
                LogLevel::Warn
            } else {
                LogLevel::Info
            };
            cx.ros
                .log(level, &format!("{}: {}", cx.node, event_text(e)));
        }
        if cycle.status.is_zeroed() {
            let line = format!("{}: command {}", cx.node, cycle.status);
            cx.errors.warn_as(cx.ros, "zeroed", line, now_ns);
        }
        cx.command(cycle.cmd, now_ns);
        if cx.diagnostics.due(now_ns) {
            self.publish_status(pipeline, &served, now_ns, cx);
        }
        let _ = self
            .diag
            .publish(cycle_diagnostics(pipeline, &served, compute_ms, now_ns));
        served.status.compute_ms = Some(compute_ms);
        let _ = self.status.publish(StringMsg {
            data: served.status.to_json(),
        });
        Ok(())
    }

    /// The grid goes out after a cloud, after the command (off the latency path).
    fn settled(&mut self, pipeline: &P, ready: bool) {
        if ready && self.outputs.publish_grid && pipeline.write_grid_msg(&mut self.grid_msg).is_ok()
        {
            self.grid_msg
                .header
                .frame_id
                .clone_from(&self.outputs.base_frame);
            let _ = self.grid.publish(self.grid_msg.clone());
        }
    }

    fn apply(&mut self, p: &mut P, changed: &P::Params) -> Result<String, String> {
        p.apply(changed)
            .map_err(|e| format!("new safety settings: {e}"))
    }

    fn inactive_values(&self) -> Vec<(String, String)> {
        self.outputs.fixed_diagnostics.clone()
    }

    fn started(&mut self, state: &str, cx: &mut Cx<'_>) -> Result<Vec<String>> {
        Ok(vec![cx.commanding_line(
            &self.outputs.describe,
            &self.cmd_topic,
            state,
        )])
    }

    fn stop(&mut self, p: &mut P) {
        p.stop();
    }
}

/// `/phantom/diagnostics` of a tick ([`diag_layout`]).
fn cycle_diagnostics<P: ServedPipeline>(
    pipeline: &P,
    served: &NodeTick,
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
