//! The `under_canopy` and `row_change` nodes: Livox cloud + IMU (+ odometry) → occupancy grid →
//! encoder → frozen decoder → safety → `/cmd_vel`, at the model's control rate.
//!
//! Topics (remap with `-r`): subscribes `/livox/lidar` (PointCloud2, sensor QoS), `/bno055/imu`
//! (Imu, sensor QoS), `/dlio/odom_node/odom` (Odometry, sensor QoS); publishes `/cmd_vel`
//! (Twist, or TwistStamped with `stamped_cmd_vel`), `/phantom/grid` (OccupancyGrid, max over
//! height bands), `/phantom/diagnostics` (Float32MultiArray, labelled) and `/phantom/status`
//! (String, one JSON object per cycle). SIGINT/SIGTERM publish a zero command before exit.
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context as _, Result};
use phantom_core::grid::GridSettings;
use phantom_core::row_change_route::RowChangeRouteSettings;
use phantom_core::safety::{SafetyInput, SafetySettings};
use phantom_msgs::{
    Float32MultiArray, Imu, MultiArrayDimension, MultiArrayLayout, OccupancyGrid, Odometry,
    PointCloud2, StringMsg,
};
use phantom_policy::Task;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use serde::Deserialize;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::diagnostics::{age_text, Diagnostics, Level};
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::pipeline::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use crate::pipeline::status::CycleStatus;
use crate::ros_params::{self, ServedParams, SAFETY_RUNTIME};
use crate::{node_common, params, ros_args::RosArgs};

/// Parameters of the grid-policy nodes (`under_canopy:` / `row_change:` in the params file).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPolicyNodeParams {
    /// Folder with `encoder.onnx` and `decoder.onnx`; a relative path is looked up under the
    /// install prefix's `share/phantom/models`. Empty: the task's bundled model
    /// (`under_canopy`, `row_change_vq`).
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
    /// Latent variant the models must be (`lpc`, `vq-lpc`, `direct`). Unset: the model's.
    pub variant: String,
    /// Whether the decoder takes the last action. Unset: the model's.
    pub conditioned: bool,
    /// Occupancy grid. Its size, resolution, origin and height bands are the model's unless
    /// set (a set value must equal the model's).
    pub grid: GridSettings,
    /// Safety filter.
    pub safety: SafetySettings,
    /// `row_change` only: its route from the pose at start-up (`row_spacing_m`,
    /// `row_end_ahead_m`, ...; see `phantom_core::row_change_route`).
    pub row_change: RowChangeRouteSettings,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl GridPolicyNodeParams {
    /// The pipeline's share of the parameters.
    pub fn pipeline_settings(&self) -> GridPolicySettings {
        GridPolicySettings {
            grid: self.grid.clone(),
            safety: self.safety.clone(),
            variant: self.variant.clone(),
            conditioned: self.conditioned,
            row_change: self.row_change.clone(),
        }
    }

    /// The bundled model a node of `task` runs when `model_dir` is empty.
    pub fn bundled_model(task: Task) -> &'static str {
        match task {
            Task::RowChange => "row_change_vq",
            _ => "under_canopy",
        }
    }
}

/// What a grid-policy node runs with: its layered parameters with everything the model
/// states about itself applied ([`crate::model_params`]), and the model folder.
#[derive(Debug, Clone)]
pub struct Configured {
    /// The parameters.
    pub params: GridPolicyNodeParams,
    /// The model folder found.
    pub model_dir: std::path::PathBuf,
    /// The node's name.
    pub node: String,
}

/// Loads a grid-policy node's parameters (`default_name`'s layers, module `params`), finds
/// its model (`model_override` replaces `model_dir`, as the CLI's `--model` does) and takes
/// from it what it states about itself.
pub fn configure(
    task: Task,
    default_name: &str,
    args: &RosArgs,
    model_override: Option<&str>,
) -> Result<Configured> {
    let mut layered = params::load_layered::<GridPolicyNodeParams>(default_name, args)?;
    if let Some(m) = model_override {
        layered.settings.model_dir = m.to_owned();
    }
    if layered.settings.model_dir.is_empty() {
        layered.settings.model_dir = GridPolicyNodeParams::bundled_model(task).to_owned();
    }
    let dir = node_common::find_model_dir(&layered.settings.model_dir)?;
    let encoder = dir.join("encoder.onnx");
    let contract = phantom_policy::read_contract(&encoder)?;
    crate::model_params::adopt_grid_policy(&mut layered, &contract, &dir)?;
    Ok(Configured {
        params: layered.settings,
        model_dir: dir,
        node: layered.node,
    })
}

impl Default for GridPolicyNodeParams {
    fn default() -> Self {
        let p = GridPolicySettings::default();
        Self {
            model_dir: String::new(),
            stamped_cmd_vel: false,
            base_frame: "base_link".into(),
            publish_grid: true,
            tick_on_cloud: false,
            variant: p.variant,
            conditioned: p.conditioned,
            grid: p.grid,
            safety: p.safety,
            row_change: p.row_change,
            use_sim_time: false,
        }
    }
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

/// Runs a grid-policy node until SIGINT/SIGTERM.
pub fn run(task: Task, default_name: &str, argv: Vec<String>) -> Result<()> {
    crate::memory::return_large_blocks_to_the_os();
    let args = RosArgs::parse(argv)?;
    let Configured {
        params: p,
        model_dir: dir,
        node: node_name,
    } = configure(task, default_name, &args, None)?;
    let settings = p.pipeline_settings();
    let config = settings.policy_config(task)?;
    let (policy, dir) = node_common::load_policy(&dir.display().to_string(), &config)?;
    let mut pipeline = GridPolicyPipeline::new(&settings, task, policy)?;
    let rate_hz = f64::from(pipeline.control_rate_hz());
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(anyhow!("model control rate {rate_hz} Hz is not usable"));
    }

    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &GridPolicyNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let (options, mut live) = ros_params::node_options(&p, served);
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics = Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let sensor = sensor_qos();
    let reliable = reliable_qos(10);
    let (cloud_name, imu_name) = (args.remap("/livox/lidar"), args.remap("/bno055/imu"));
    let mut cloud_sub = ros.subscribe::<PointCloud2>(&cloud_name, &sensor)?;
    let mut imu_sub = ros.subscribe::<Imu>(&imu_name, &sensor)?;
    let odom_name = args.remap("/dlio/odom_node/odom");
    let mut odom_sub = ros.subscribe::<Odometry>(&odom_name, &sensor)?;
    let cmd_name = args.remap("/cmd_vel");
    let cmd_pub = CmdVelPublisher::new(&mut ros, &cmd_name, p.stamped_cmd_vel, &p.base_frame)?;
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
    let mut events = Events::with_capacity(16);

    ros.log(LogLevel::Info, &format!(
        "{node_name}: models {} ({:?}, conditioned {}), {rate_hz} Hz, domain {}, cmd_vel on {cmd_name} ({})",
        dir.display(), config.variant, config.conditioned, ros.domain_id, cmd_pub.kind()
    ));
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
        loop {
            match cloud_sub.take() {
                Ok(Some((cloud, _))) => {
                    let recv_ns = ros.now_ns();
                    diagnostics.count("cloud");
                    match pipeline.on_cloud(&cloud, recv_ns) {
                        Ok(()) => cloud_ready = true,
                        Err(e) => errors.error(&ros, format!("{}: {e}", cloud_name), recv_ns),
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    errors.error(
                        &ros,
                        format!("{}: undecodable message: {e:?}", cloud_name),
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
                    diagnostics.count("imu");
                    if let Err(e) = pipeline.on_imu(&imu, recv_ns) {
                        errors.error(&ros, format!("{}: {e}", imu_name), recv_ns);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    errors.error(
                        &ros,
                        format!("{}: undecodable message: {e:?}", imu_name),
                        ros.now_ns(),
                    );
                    break;
                }
            }
        }
        loop {
            match odom_sub.take() {
                Ok(Some((odom, _))) => {
                    diagnostics.count("odom");
                    pipeline.on_odom(&odom, ros.now_ns());
                }
                Ok(None) => break,
                Err(e) => {
                    errors.error(
                        &ros,
                        format!("{}: undecodable message: {e:?}", odom_name),
                        ros.now_ns(),
                    );
                    break;
                }
            }
        }
        let now_ns = ros.now_ns();
        if let Some(changed) = live.changed() {
            match pipeline.set_safety(&changed.pipeline_settings(), task) {
                Ok(()) => ros.log(
                    LogLevel::Info,
                    &format!(
                        "{node_name}: safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
                        changed.safety.max_v_m_s, changed.safety.max_omega_rad_s
                    ),
                ),
                Err(e) => errors.error(
                    &ros,
                    format!("{node_name}: new safety settings: {e}"),
                    now_ns,
                ),
            }
        }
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
        diagnostics.count("tick");
        diagnostics.compute_ms(compute_ms);
        if let Some(e) = &error {
            policy_errors += 1;
            errors.error(&ros, e.to_string(), now_ns);
        }
        if cycle.status.is_zeroed() {
            errors.warn_as(
                &ros,
                "zeroed",
                format!("{node_name}: command zeroed: {}", cycle.status),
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
            } else if cycle.status.is_zeroed() {
                (Level::Warn, format!("holding still: {}", cycle.status))
            } else {
                (Level::Ok, "driving".to_owned())
            };
            let mut values = vec![
                ("model_dir".to_owned(), dir.display().to_string()),
                ("control_rate_hz".to_owned(), format!("{rate_hz}")),
                ("safety".to_owned(), cycle.status.to_string()),
                ("cmd_v_m_s".to_owned(), format!("{:.3}", cycle.cmd.v_m_s)),
                (
                    "cmd_omega_rad_s".to_owned(),
                    format!("{:.3}", cycle.cmd.omega_rad_s),
                ),
                ("policy_errors".to_owned(), policy_errors.to_string()),
            ];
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
        let status = CycleStatus::of(&cycle, now_ns, Some(compute_ms));
        let _ = status_pub.publish(StringMsg {
            data: status.to_json(),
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
    pipeline.stop();
    cmd_pub.publish_zero(&ros)?;
    ros.log(
        LogLevel::Info,
        &format!("{node_name}: stopped, zero command sent"),
    );
    Ok(())
}
