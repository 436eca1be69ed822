//! The grid nodes' loop (`under_canopy`, `row_change`, `field`): Livox cloud + IMU + odometry
//! in, a control tick at the model's rate, `/cmd_vel`, `/phantom/grid`,
//! `/phantom/diagnostics`, `/phantom/status` and `/diagnostics` out, live parameter changes,
//! and a zero command on SIGINT/SIGTERM. The pipeline behind it is a [`ServedPipeline`]; the
//! field node's also takes `/phantom/resume` (std_msgs/String, a person's note) to continue
//! after a wait.
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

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
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_args::RosArgs;
use crate::ros_params::{self, ServedParams};
use phantom_pipelines::NodePipeline;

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

/// Serves `pipeline` until SIGINT/SIGTERM, with `params` on the parameter services.
pub fn serve<P: ServedPipeline>(
    mut pipeline: P,
    params: &P::Params,
    served: ServedParams<P::Params>,
    settings: &LoopSettings,
    args: &RosArgs,
) -> Result<()> {
    let node_name = &settings.node;
    let rate_hz = f64::from(pipeline.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }
    let (options, mut live) = ros_params::node_options(params, served);
    let mut ros = RosNode::start_with(node_name, args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), node_name)?;
    let sensor = sensor_qos();
    let reliable = reliable_qos(10);
    let (cloud_name, imu_name) = (args.remap("/livox/lidar"), args.remap("/bno055/imu"));
    let mut cloud_sub = ros.subscribe::<PointCloud2>(&cloud_name, &sensor)?;
    let mut imu_sub = ros.subscribe::<Imu>(&imu_name, &sensor)?;
    let odom_name = args.remap("/dlio/odom_node/odom");
    let mut odom_sub = ros.subscribe::<Odometry>(&odom_name, &sensor)?;
    let resume_name = args.remap("/phantom/resume");
    let mut resume_sub = if P::RESUMABLE {
        Some(ros.subscribe::<StringMsg>(&resume_name, &reliable)?)
    } else {
        None
    };
    let cmd_name = args.remap("/cmd_vel");
    let cmd_pub = CmdVelPublisher::new(
        &mut ros,
        &cmd_name,
        settings.stamped_cmd_vel,
        &settings.base_frame,
    )?;
    let grid_pub =
        ros.publisher::<OccupancyGrid>(&args.remap("/phantom/grid"), &reliable_qos(1))?;
    let diag_pub =
        ros.publisher::<Float32MultiArray>(&args.remap("/phantom/diagnostics"), &reliable)?;
    let status_pub = ros.publisher::<StringMsg>(&args.remap("/phantom/status"), &reliable)?;

    let term = shutdown_flag()?;
    let mut poll = Poll::new().context("creating the poller")?;
    poll.registry()
        .register(&mut cloud_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut imu_sub, Token(1), Interest::READABLE)?;
    poll.registry()
        .register(&mut odom_sub, Token(2), Interest::READABLE)?;
    if let Some(sub) = &mut resume_sub {
        poll.registry()
            .register(sub, Token(3), Interest::READABLE)?;
    }
    let mut events = Events::with_capacity(16);

    ros.log(
        LogLevel::Info,
        &format!(
            "{node_name}: {}, {rate_hz} Hz, domain {}, cmd_vel on {cmd_name} ({})",
            settings.describe,
            ros.domain_id,
            cmd_pub.kind()
        ),
    );
    let period_ns = (1e9 / rate_hz) as u64;
    let mut next_tick_ns = ros.now_ns() + period_ns;
    let mut grid_msg = OccupancyGrid::default();
    let mut errors = ThrottledLog::default();
    let mut policy_errors = 0u64;
    let layout = diag_layout(pipeline.latent().len().max(1));
    while !term.load(Ordering::Relaxed) {
        let mut cloud_ready = false;
        let now_ns = ros.now_ns();
        let wait = Duration::from_nanos(next_tick_ns.saturating_sub(now_ns).min(50_000_000));
        if let Err(e) = poll.poll(&mut events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        drain!(cloud_sub, cloud_name, ros, errors, |cloud| {
            let recv_ns = ros.now_ns();
            diagnostics.count("cloud");
            match pipeline.on_cloud(&cloud, recv_ns) {
                Ok(()) => cloud_ready = true,
                Err(e) => errors.error(&ros, format!("{cloud_name}: {e}"), recv_ns),
            }
        });
        drain!(imu_sub, imu_name, ros, errors, |imu| {
            let recv_ns = ros.now_ns();
            diagnostics.count("imu");
            if let Err(e) = pipeline.on_imu(&imu, recv_ns) {
                errors.error(&ros, format!("{imu_name}: {e}"), recv_ns);
            }
        });
        drain!(odom_sub, odom_name, ros, errors, |odom| {
            diagnostics.count("odom");
            pipeline.on_odom(&odom, ros.now_ns());
        });
        if let Some(sub) = &mut resume_sub {
            drain!(sub, resume_name, ros, errors, |note| {
                let line = match pipeline.resume_at(ros.now_ns()) {
                    Some(events) => format!(
                        "{node_name}: {} (note: {:?})",
                        events.iter().map(event_text).collect::<Vec<_>>().join("; "),
                        note.data
                    ),
                    None => format!("{node_name}: resume ignored: not waiting for a person"),
                };
                ros.log(LogLevel::Info, &line);
            });
        }
        let now_ns = ros.now_ns();
        if let Some(changed) = live.changed() {
            match pipeline.apply(&changed) {
                Ok(line) => ros.log(LogLevel::Info, &format!("{node_name}: {line}")),
                Err(e) => errors.error(
                    &ros,
                    format!("{node_name}: new safety settings: {e}"),
                    now_ns,
                ),
            }
        }
        let on_cloud = settings.tick_on_cloud && cloud_ready;
        let publish_grid = |pipeline: &P, grid_msg: &mut OccupancyGrid| {
            if cloud_ready && settings.publish_grid && pipeline.write_grid_msg(grid_msg).is_ok() {
                grid_msg.header.frame_id.clone_from(&settings.base_frame);
                let _ = grid_pub.publish(grid_msg.clone());
            }
        };
        if now_ns < next_tick_ns && !on_cloud {
            publish_grid(&pipeline, &mut grid_msg);
            continue;
        }
        let started = Instant::now();
        let mut served = pipeline.node_tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        let cycle = &served.cycle;
        diagnostics.count("tick");
        diagnostics.compute_ms(compute_ms);
        if let Some(e) = &served.error {
            policy_errors += 1;
            errors.error(&ros, e.to_string(), now_ns);
        }
        for e in &served.events {
            let level = if matches!(e, MissionEvent::Intervention(_)) {
                LogLevel::Warn
            } else {
                LogLevel::Info
            };
            ros.log(level, &format!("{node_name}: {}", event_text(e)));
        }
        let (mut field_values, field_state) = served
            .status
            .field
            .as_ref()
            .map(field_diagnostics)
            .unwrap_or_default();
        if cycle.status.is_zeroed() {
            errors.warn_as(
                &ros,
                "zeroed",
                format!("{node_name}: command {}", cycle.status),
                now_ns,
            );
        }
        if let Err(e) = cmd_pub.publish(cycle.cmd, now_ns) {
            // A slow reader backs up the reliable writer; drop this command, not the node.
            errors.error(&ros, e.to_string(), now_ns);
        }
        if diagnostics.due(now_ns) {
            let safety = pipeline.safety();
            let (level, message) = if policy_errors > 0 {
                (Level::Error, format!("{policy_errors} policy steps failed"))
            } else if let Some(state) = field_state {
                state
            } else if cycle.status.is_zeroed() {
                (Level::Warn, format!("holding still: {}", cycle.status))
            } else {
                (Level::Ok, "driving".to_owned())
            };
            let mut values = settings.fixed_diagnostics.clone();
            values.extend([
                ("control_rate_hz".to_owned(), format!("{rate_hz}")),
                ("safety".to_owned(), cycle.status.to_string()),
                ("cmd_v_m_s".to_owned(), format!("{:.3}", cycle.cmd.v_m_s)),
                (
                    "cmd_omega_rad_s".to_owned(),
                    format!("{:.3}", cycle.cmd.omega_rad_s),
                ),
                ("policy_errors".to_owned(), policy_errors.to_string()),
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
            policy_errors = 0;
        }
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
        let _ = diag_pub.publish(Float32MultiArray {
            layout: layout.clone(),
            data,
        });
        served.status.compute_ms = Some(compute_ms);
        let _ = status_pub.publish(StringMsg {
            data: served.status.to_json(),
        });
        // The grid goes out after the command, off the latency path.
        publish_grid(&pipeline, &mut grid_msg);
        if on_cloud {
            // Event-driven: the timer only guards staleness, one period after this cycle.
            next_tick_ns = now_ns + period_ns;
            continue;
        }
        next_tick_ns = crate::node_common::next_tick_ns(next_tick_ns, now_ns, period_ns);
    }
    pipeline.stop();
    cmd_pub.stop(&ros, node_name)
}
