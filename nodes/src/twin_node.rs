//! The `twin` node: the digital twin as a stand-in robot for software-in-the-loop runs. It
//! integrates `/cmd_vel` (Twist) through the twin (`params/twin.yaml`, section `twin:`) at
//! 50 Hz on the node's clock and publishes `/dlio/odom_node/odom` (Odometry, odom → base_link),
//! `/bno055/imu` (Imu: orientation, gyro) and `/phantom/twin/status` (String: one JSON object
//! per tick, what it rested on, so `phantom replay --node twin` reproduces a recording bit for
//! bit). A command older than 0.5 s counts as zero, as a real base's watchdog would. The step
//! is [`phantom_pipelines::twin::TwinPipeline`]; this file is its DDS (served by
//! [`crate::node_loop`]). Managed (lifecycle):
//! only an active twin moves and publishes.
use anyhow::{anyhow, Result};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, StringMsg};
use phantom_pipelines::twin::{TwinPipeline, STEP_S};
use ros2_client::Publisher;

use crate::dds::{reliable_qos, sensor_qos};
use crate::node_loop::{
    self, Cadence, CatchUp, Cx, Input, LoopSettings, Msg, Received, Served, Taken,
};
use crate::{params, ros_args::RosArgs};

/// The twin's status topic.
pub const STATUS_TOPIC: &str = "/phantom/twin/status";

/// The node's pipeline for `p` (what the live node makes on `configure`, and its replay).
pub fn pipeline_of(p: &TwinParams) -> Result<TwinPipeline> {
    TwinPipeline::new(p).map_err(|e| anyhow!("twin params: {e}"))
}

/// The twin as the loop serves it: its odometry, IMU and status publishers.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct TwinNode {
    odom: Publisher<Odometry>,
    imu: Publisher<Imu>,
    status: Publisher<StringMsg>,
    effects: usize,
}

impl Served for TwinNode {
    type Pipeline = TwinPipeline;
    type Params = TwinParams;

    fn inputs(&self) -> Vec<Input> {
        vec![Input::Cmd]
    }

    fn take(
        &mut self,
        twin: &mut TwinPipeline,
        msg: Msg<'_>,
        at: Received,
        _: &mut Cx<'_>,
    ) -> Result<Taken> {
        if let Msg::Cmd(t) = msg {
            twin.on_cmd(t, at.recv_ns, at.source_ns);
        }
        Ok(Taken::Taken)
    }

    fn cadence(&self, _: &TwinPipeline) -> Cadence {
        Cadence::Timer {
            period_ns: (STEP_S * 1e9) as u64,
            catch_up: CatchUp::All,
            on_ready: false,
        }
    }

    /// One step: odometry, IMU, the status and `/diagnostics`.
    fn tick(&mut self, twin: &mut TwinPipeline, now: u64, cx: &mut Cx<'_>) -> Result<()> {
        let tick = twin.tick(now);
        cx.diagnostics.count("step");
        if cx.diagnostics.due(now) {
            cx.diagnostics.publish(
                now,
                crate::diagnostics::Level::Ok,
                "simulating".to_owned(),
                vec![(
                    "effects".to_owned(),
                    twin.twin().effects().len().to_string(),
                )],
            );
        }
        self.odom
            .publish(tick.odom)
            .map_err(|e| anyhow!("publishing odometry: {e:?}"))?;
        self.imu
            .publish(tick.imu)
            .map_err(|e| anyhow!("publishing imu: {e:?}"))?;
        let _ = self.status.publish(StringMsg {
            data: tick.status.to_json(),
        });
        Ok(())
    }

    fn apply(&mut self, _: &mut TwinPipeline, _: &TwinParams) -> Result<String, String> {
        Err("the twin's parameters are fixed at start".to_owned())
    }

    fn started(&mut self, _state: &str, cx: &mut Cx<'_>) -> Result<Vec<String>> {
        Ok(vec![format!(
            "twin: {} effects, {} Hz, domain {}",
            self.effects,
            1.0 / STEP_S,
            cx.ros.domain_id
        )])
    }
}

/// Runs `twin` until SIGINT/SIGTERM. Managed: only an active twin integrates and publishes;
/// configure (and an activation after it ran) starts it at the origin, as a robot put back
/// at its start; cleanup drops it.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args.node_name.clone().unwrap_or_else(|| "twin".to_owned());
    let p: TwinParams = params::load("twin", &args)?;
    let effects = pipeline_of(&p)?.twin().effects().len();
    let served = crate::ros_params::ServedParams {
        runtime: &[],
        validate: |_: &TwinParams| Ok(()),
    };
    let mut make = |_: Option<&TwinParams>| pipeline_of(&p);
    let settings = LoopSettings {
        node: node_name,
        cmd_vel: None,
        diagnostics: true,
        autostart: params::node_level("twin", &args)?.autostart,
    };
    node_loop::serve(&mut make, &p, served, &settings, &args, |ros| {
        Ok(TwinNode {
            odom: ros.publisher::<Odometry>(&args.remap("/dlio/odom_node/odom"), &sensor_qos())?,
            imu: ros.publisher::<Imu>(&args.remap("/bno055/imu"), &sensor_qos())?,
            status: ros.publisher::<StringMsg>(&args.remap(STATUS_TOPIC), &reliable_qos(50))?,
            effects,
        })
    })
}
