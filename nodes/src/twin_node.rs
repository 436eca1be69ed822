//! The `twin` node: the digital twin as a stand-in robot for software-in-the-loop runs. It
//! integrates `/cmd_vel` (Twist) through the twin (`params/twin.yaml`, section `twin:`) at
//! 50 Hz on the node's clock and publishes `/dlio/odom_node/odom` (Odometry, odom → base_link),
//! `/bno055/imu` (Imu: orientation, gyro) and `/phantom/twin/status` (String: one JSON object
//! per tick, what it rested on, so `phantom replay --node twin` reproduces a recording bit for
//! bit). A command older than 0.5 s counts as zero, as a real base's watchdog would. The step
//! is [`phantom_pipelines::twin::TwinPipeline`]; this file is its DDS. Managed (lifecycle):
//! only an active twin moves and publishes.
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{anyhow, Result};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, StringMsg, Twist};
use phantom_pipelines::twin::{TwinPipeline, STEP_S};
use ros2_client::ros2::LogLevel;

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::lifecycle::Callback;
use crate::node_common::shutdown_flag;
use crate::{params, ros_args::RosArgs};

/// The twin's status topic.
pub const STATUS_TOPIC: &str = "/phantom/twin/status";

/// The node's pipeline for `p` (what the live node makes on `configure`, and its replay).
pub fn pipeline_of(p: &TwinParams) -> Result<TwinPipeline> {
    TwinPipeline::new(p).map_err(|e| anyhow!("twin params: {e}"))
}

/// Runs `twin` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args.node_name.clone().unwrap_or_else(|| "twin".to_owned());
    let p: TwinParams = params::load("twin", &args)?;
    let effects = pipeline_of(&p)?.twin().effects().len();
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
    let status_pub = ros.publisher::<StringMsg>(&args.remap(STATUS_TOPIC), &reliable_qos(50))?;
    // Managed: only an active twin integrates and publishes; configure (and an activation
    // after it ran) starts it at the origin, as a robot put back at its start; cleanup drops it.
    let mut lifecycle = crate::lifecycle_server::LifecycleServer::new(&mut ros, &args)?;
    let mut make = |_: Option<&()>| pipeline_of(&p);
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
    let mut next_ns = ros.now_ns();
    while !term.load(Ordering::Relaxed) {
        lifecycle.serve(&ros, &mut |c: Callback| slot.on(c, None, &ros));
        while let Ok(Some((t, info))) = cmd_sub.take() {
            let source_ns = info
                .source_timestamp()
                .and_then(|s| u64::try_from(s.to_nanos()).ok());
            if let Some(twin) = slot.pipeline.as_mut() {
                twin.on_cmd(&t, ros.now_ns(), source_ns);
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
        let tick = twin.tick(now);
        diagnostics.count("step");
        if diagnostics.due(now) {
            diagnostics.publish(
                now,
                crate::diagnostics::Level::Ok,
                "simulating".to_owned(),
                vec![(
                    "effects".to_owned(),
                    twin.twin().effects().len().to_string(),
                )],
            );
        }
        odom_pub
            .publish(tick.odom)
            .map_err(|e| anyhow!("publishing odometry: {e:?}"))?;
        imu_pub
            .publish(tick.imu)
            .map_err(|e| anyhow!("publishing imu: {e:?}"))?;
        let _ = status_pub.publish(StringMsg {
            data: tick.status.to_json(),
        });
    }
    ros.log(LogLevel::Info, "twin: stopped");
    Ok(())
}
