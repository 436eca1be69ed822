//! The `under_canopy` and `row_change` nodes: Livox cloud + IMU (+ odometry) → occupancy grid →
//! encoder → frozen decoder → safety → `/cmd_vel`, at the model's control rate.
//!
//! Topics (remap with `-r`): subscribes `/livox/lidar` (PointCloud2, sensor QoS), `/bno055/imu`
//! (Imu, sensor QoS), `/dlio/odom_node/odom` (Odometry, sensor QoS); publishes `/cmd_vel`
//! (Twist, or TwistStamped with `stamped_cmd_vel`), `/phantom/grid` (OccupancyGrid, max over
//! height bands), `/phantom/diagnostics` (Float32MultiArray, labelled) and `/phantom/status`
//! (String, one JSON object per cycle). SIGINT/SIGTERM publish a zero command before exit.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context as _, Result};
use phantom_core::grid::GridSettings;
use phantom_core::safety::{SafetyInput, SafetySettings, VelocityCommand};
use phantom_msgs::{
    Float32MultiArray, Header, Imu, MultiArrayDimension, MultiArrayLayout, OccupancyGrid, Odometry,
    PointCloud2, StringMsg, Time, Twist, TwistStamped, Vector3,
};
use phantom_policy::{Policy, Task};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use serde::Deserialize;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::pipeline::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use crate::{install_layout, params, ros_args::RosArgs};

/// Parameters of the grid-policy nodes (`under_canopy:` / `row_change:` in the params file).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPolicyNodeParams {
    /// Folder with `encoder.onnx` and `decoder.onnx`; a relative path is looked up under the
    /// install prefix's `share/phantom/models`.
    pub model_dir: String,
    /// Publish `geometry_msgs/TwistStamped` instead of `Twist` on `/cmd_vel`.
    pub stamped_cmd_vel: bool,
    /// Frame of the command and the grid.
    pub base_frame: String,
    /// Publish the grid on `/phantom/grid` after each cloud.
    pub publish_grid: bool,
    /// Run a control cycle as soon as each cloud's grid is built (event-driven, lowest latency)
    /// instead of on the model-rate timer. The safety filter still zeroes stale inputs on the
    /// timer.
    pub tick_on_cloud: bool,
    /// Latent variant the models must be (`lpc`, `vq-lpc`, `direct`).
    pub variant: String,
    /// Whether the decoder takes the last action.
    pub conditioned: bool,
    /// Occupancy grid.
    pub grid: GridSettings,
    /// Safety filter.
    pub safety: SafetySettings,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl GridPolicyNodeParams {
    fn defaults_for(task: Task) -> Self {
        let model_dir = match task {
            Task::RowChange => "row_change",
            _ => "under_canopy",
        };
        Self {
            model_dir: model_dir.into(),
            ..Self::default()
        }
    }
}

impl Default for GridPolicyNodeParams {
    fn default() -> Self {
        let p = GridPolicySettings::default();
        Self {
            model_dir: "under_canopy".into(),
            stamped_cmd_vel: false,
            base_frame: "base_link".into(),
            publish_grid: true,
            tick_on_cloud: false,
            variant: p.variant,
            conditioned: p.conditioned,
            grid: p.grid,
            safety: p.safety,
            use_sim_time: false,
        }
    }
}

fn diag_layout(latent_len: usize) -> MultiArrayLayout {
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

/// Runs a grid-policy node until SIGINT/SIGTERM.
pub fn run(task: Task, default_name: &str, argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args
        .node_name
        .clone()
        .unwrap_or_else(|| default_name.to_owned());
    let mut p: GridPolicyNodeParams = params::load(&node_name, &args)?;
    if p.model_dir.is_empty() {
        p.model_dir = GridPolicyNodeParams::defaults_for(task).model_dir;
    }
    let settings = GridPolicySettings {
        grid: p.grid.clone(),
        safety: p.safety.clone(),
        variant: p.variant.clone(),
        conditioned: p.conditioned,
    };
    let config = settings.policy_config(task)?;
    let dir = install_layout::resolve(&p.model_dir, "models").ok_or_else(|| {
        anyhow!(
            "model_dir {:?} not found (searched {:?})",
            p.model_dir,
            install_layout::share_dirs()
        )
    })?;
    let policy = Policy::load(
        &dir.join("encoder.onnx"),
        &dir.join("decoder.onnx"),
        &config,
    )
    .with_context(|| format!("loading the models in {}", dir.display()))?;
    let mut pipeline = GridPolicyPipeline::new(&settings, policy)?;
    let rate_hz = f64::from(pipeline.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }

    let mut ros = RosNode::start(&node_name, &args)?;
    let sensor = sensor_qos();
    let cloud_topic = ros.topic::<PointCloud2>(&args.remap("/livox/lidar"), &sensor)?;
    let imu_topic = ros.topic::<Imu>(&args.remap("/bno055/imu"), &sensor)?;
    let odom_topic = ros.topic::<Odometry>(&args.remap("/dlio/odom_node/odom"), &sensor)?;
    let reliable = reliable_qos(10);
    let cmd_name = args.remap("/cmd_vel");
    let mut cloud_sub = ros
        .node
        .create_subscription::<PointCloud2>(&cloud_topic, None)
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut imu_sub = ros
        .node
        .create_subscription::<Imu>(&imu_topic, None)
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut odom_sub = ros
        .node
        .create_subscription::<Odometry>(&odom_topic, None)
        .map_err(|e| anyhow!("{e:?}"))?;
    let twist_pub = if p.stamped_cmd_vel {
        None
    } else {
        let t = ros.topic::<Twist>(&cmd_name, &reliable)?;
        Some(
            ros.node
                .create_publisher::<Twist>(&t, None)
                .map_err(|e| anyhow!("{e:?}"))?,
        )
    };
    let stamped_pub = if p.stamped_cmd_vel {
        let t = ros.topic::<TwistStamped>(&cmd_name, &reliable)?;
        Some(
            ros.node
                .create_publisher::<TwistStamped>(&t, None)
                .map_err(|e| anyhow!("{e:?}"))?,
        )
    } else {
        None
    };
    let grid_t = ros.topic::<OccupancyGrid>(&args.remap("/phantom/grid"), &reliable_qos(1))?;
    let grid_pub = ros
        .node
        .create_publisher::<OccupancyGrid>(&grid_t, None)
        .map_err(|e| anyhow!("{e:?}"))?;
    let diag_t = ros.topic::<Float32MultiArray>(&args.remap("/phantom/diagnostics"), &reliable)?;
    let diag_pub = ros
        .node
        .create_publisher::<Float32MultiArray>(&diag_t, None)
        .map_err(|e| anyhow!("{e:?}"))?;
    let status_t = ros.topic::<StringMsg>(&args.remap("/phantom/status"), &reliable)?;
    let status_pub = ros
        .node
        .create_publisher::<StringMsg>(&status_t, None)
        .map_err(|e| anyhow!("{e:?}"))?;

    let term = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&term))
            .context("installing signal handlers")?;
    }
    let mut poll = Poll::new().context("creating the poller")?;
    poll.registry()
        .register(&mut cloud_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut imu_sub, Token(1), Interest::READABLE)?;
    poll.registry()
        .register(&mut odom_sub, Token(2), Interest::READABLE)?;
    let mut events = Events::with_capacity(16);

    ros.log(LogLevel::Info, &format!(
        "{node_name}: models {} ({:?}, conditioned {}), {rate_hz} Hz, domain {}, cmd_vel on {cmd_name} ({})",
        dir.display(), config.variant, config.conditioned, ros.domain_id,
        if p.stamped_cmd_vel { "TwistStamped" } else { "Twist" }
    ));
    let publish_cmd = |cmd: VelocityCommand, now_ns: u64| -> Result<()> {
        let twist = Twist {
            linear: Vector3 {
                x: cmd.v_m_s,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: cmd.omega_rad_s,
            },
        };
        if let Some(publisher) = &twist_pub {
            publisher
                .publish(twist)
                .map_err(|e| anyhow!("publishing cmd_vel: {e:?}"))?;
        }
        if let Some(publisher) = &stamped_pub {
            let header = Header {
                stamp: Time::from_nanos(now_ns),
                frame_id: p.base_frame.clone(),
            };
            publisher
                .publish(TwistStamped { header, twist })
                .map_err(|e| anyhow!("publishing cmd_vel: {e:?}"))?;
        }
        Ok(())
    };

    let period_ns = (1e9 / rate_hz) as u64;
    let mut next_tick_ns = ros.now_ns() + period_ns;
    let mut grid_msg = OccupancyGrid::default();
    let mut last_error_log: Option<(String, u64)> = None;
    let layout = diag_layout(pipeline.latent().len().max(1));
    let mut log_throttled = |ros: &RosNode, msg: String, now_ns: u64| {
        // The same error at 10 Hz would flood /rosout: say it once a second.
        let repeat =
            matches!(&last_error_log, Some((m, t)) if *m == msg && now_ns < t + 1_000_000_000);
        if !repeat {
            ros.log(LogLevel::Error, &msg);
            last_error_log = Some((msg, now_ns));
        }
    };
    while !term.load(Ordering::Relaxed) {
        let mut cloud_ready = false;
        let now_ns = ros.now_ns();
        let wait = Duration::from_nanos(next_tick_ns.saturating_sub(now_ns).min(50_000_000));
        if let Err(e) = poll.poll(&mut events, Some(wait)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("polling subscriptions");
            }
        }
        loop {
            match cloud_sub.take() {
                Ok(Some((cloud, _))) => {
                    let recv_ns = ros.now_ns();
                    match pipeline.on_cloud(&cloud, recv_ns) {
                        Ok(()) => cloud_ready = true,
                        Err(e) => log_throttled(
                            &ros,
                            format!("{}: {e}", args.remap("/livox/lidar")),
                            recv_ns,
                        ),
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    log_throttled(
                        &ros,
                        format!("{}: undecodable message: {e:?}", args.remap("/livox/lidar")),
                        ros.now_ns(),
                    );
                    break;
                }
            }
        }
        loop {
            match imu_sub.take() {
                Ok(Some((imu, _))) => {
                    let recv_ns = ros.now_ns();
                    if let Err(e) = pipeline.on_imu(&imu, recv_ns) {
                        log_throttled(&ros, format!("{}: {e}", args.remap("/bno055/imu")), recv_ns);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    log_throttled(
                        &ros,
                        format!("{}: undecodable message: {e:?}", args.remap("/bno055/imu")),
                        ros.now_ns(),
                    );
                    break;
                }
            }
        }
        loop {
            match odom_sub.take() {
                Ok(Some((_odom, _))) => pipeline.on_odom(ros.now_ns()),
                Ok(None) => break,
                Err(_) => break,
            }
        }
        let now_ns = ros.now_ns();
        let on_cloud = p.tick_on_cloud && cloud_ready;
        let publish_grid = |pipeline: &GridPolicyPipeline, grid_msg: &mut OccupancyGrid| {
            if cloud_ready && p.publish_grid && pipeline.write_grid_msg(grid_msg).is_ok() {
                grid_msg.header.frame_id.clone_from(&p.base_frame);
                let _ = grid_pub.publish(grid_msg.clone());
            }
        };
        if now_ns < next_tick_ns && !on_cloud {
            publish_grid(&pipeline, &mut grid_msg);
            continue;
        }
        let started = Instant::now();
        let (cycle, error) = pipeline.tick(now_ns);
        let compute_ms = started.elapsed().as_secs_f64() * 1e3;
        if let Some(e) = error {
            log_throttled(&ros, e.to_string(), now_ns);
        }
        publish_cmd(cycle.cmd, now_ns)?;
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
        let status = serde_json::json!({
            "t_ns": now_ns,
            "grid_stamp_ns": cycle.grid_stamp_ns,
            "policy": cycle.policy.map(|o| [o.v_m_s, o.omega_rad_s]),
            "cmd": [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            "safety": cycle.status.to_string(),
            "compute_ms": compute_ms,
        });
        let _ = status_pub.publish(StringMsg {
            data: status.to_string(),
        });
        // The grid goes out after the command, off the latency path.
        publish_grid(&pipeline, &mut grid_msg);
        if on_cloud {
            // Event-driven: the timer only guards staleness, one period after this cycle.
            next_tick_ns = now_ns + period_ns;
            continue;
        }
        next_tick_ns += period_ns;
        if next_tick_ns <= now_ns {
            // Fell behind (suspended, overloaded): skip the missed ticks rather than burst.
            next_tick_ns = now_ns + period_ns;
        }
    }
    let zero = pipeline.stop();
    for _ in 0..3 {
        publish_cmd(zero, ros.now_ns())?;
        std::thread::sleep(Duration::from_millis(20));
    }
    ros.log(
        LogLevel::Info,
        &format!("{node_name}: stopped, zero command sent"),
    );
    Ok(())
}
