//! The `twin` node: the digital twin as a stand-in robot for software-in-the-loop runs. It
//! integrates `/cmd_vel` (Twist) through the twin (`params/twin.yaml`, section `twin:`) at
//! 50 Hz on the node's clock and publishes `/dlio/odom_node/odom` (Odometry, odom → base_link)
//! and `/bno055/imu` (Imu: orientation, gyro). A command older than 0.5 s counts as zero, as a
//! real base's watchdog would. Managed (lifecycle): only an active twin moves and publishes.
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{anyhow, Result};
use phantom_core::twin::{Twin, TwinInput, TwinParams};
use phantom_msgs::{Imu, Odometry, Twist};
use ros2_client::ros2::LogLevel;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::lifecycle::Callback;
use crate::node_common::shutdown_flag;
use crate::{params, ros_args::RosArgs};

const STEP_S: f64 = 0.02;
const CMD_TIMEOUT_NS: u64 = 500_000_000;

/// Runs `twin` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args.node_name.clone().unwrap_or_else(|| "twin".to_owned());
    let p: TwinParams = params::load("twin", &args)?;
    let effects = Twin::new(&p)
        .map_err(|e| anyhow!("twin params: {e}"))?
        .effects()
        .len();
    let served = crate::ros_params::ServedParams {
        runtime: &[],
        validate: |_: &TwinParams| Ok(()),
    };
    let (options, _live) = crate::ros_params::node_options(&p, served);
    let mut ros = RosNode::start_with(&node_name, &args, options)?;
    let mut diagnostics =
        crate::diagnostics::Diagnostics::new(&mut ros, &args.remap("/diagnostics"), &node_name)?;
    let cmd_sub = ros.subscribe::<Twist>(&args.remap("/cmd_vel"), &reliable_qos(10))?;
    let odom_pub = ros.publisher::<Odometry>(&args.remap("/dlio/odom_node/odom"), &sensor_qos())?;
    let imu_pub = ros.publisher::<Imu>(&args.remap("/bno055/imu"), &sensor_qos())?;
    // Managed: only an active twin integrates and publishes; configure (and an activation
    // after it ran) starts it at the origin, as a robot put back at its start; cleanup drops it.
    let mut lifecycle = crate::lifecycle_server::LifecycleServer::new(&mut ros, &args)?;
    let mut make = |_: Option<&()>| Twin::new(&p).map_err(|e| anyhow!("twin params: {e}"));
    let mut slot = crate::lifecycle_slot::PipelineSlot::new(&mut make);
    if params::node_level("twin", &args)?.autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| slot.on(c, None, &ros))?;
    }
    let term = shutdown_flag()?;
    ros.log(
        LogLevel::Info,
        &format!(
            "twin: {} effects, {} Hz, domain {}",
            effects,
            1.0 / STEP_S,
            ros.domain_id
        ),
    );
    let mut cmd = TwinInput::default();
    let mut cmd_ns = 0u64;
    let mut next_ns = ros.now_ns();
    while !term.load(Ordering::Relaxed) {
        lifecycle.serve(&ros, &mut |c: Callback| slot.on(c, None, &ros));
        while let Ok(Some((t, _))) = cmd_sub.take() {
            if t.linear.x.is_finite() && t.angular.z.is_finite() {
                cmd = TwinInput::new(t.linear.x, t.angular.z);
                cmd_ns = ros.now_ns();
            }
        }
        let now = ros.now_ns();
        if now < next_ns {
            std::thread::sleep(Duration::from_nanos((next_ns - now).min(5_000_000)));
            continue;
        }
        next_ns += (STEP_S * 1e9) as u64;
        let Some(twin) = slot.pipeline.as_mut().filter(|_| lifecycle.is_active()) else {
            lifecycle.report_inactive(&mut diagnostics, now, Vec::new());
            continue;
        };
        slot.drove = true;
        let input = if now.saturating_sub(cmd_ns) > CMD_TIMEOUT_NS {
            TwinInput::default()
        } else {
            cmd
        };
        let s = twin.step(input, STEP_S);
        diagnostics.count("step");
        if diagnostics.due(now) {
            diagnostics.publish(
                now,
                crate::diagnostics::Level::Ok,
                "simulating".to_owned(),
                vec![("effects".to_owned(), twin.effects().len().to_string())],
            );
        }
        let odom = phantom_pipelines::sensors::odometry(&s, now);
        odom_pub
            .publish(odom)
            .map_err(|e| anyhow!("publishing odometry: {e:?}"))?;
        let imu = phantom_pipelines::sensors::imu(&s, now);
        imu_pub
            .publish(imu)
            .map_err(|e| anyhow!("publishing imu: {e:?}"))?;
    }
    ros.log(LogLevel::Info, "twin: stopped");
    Ok(())
}
