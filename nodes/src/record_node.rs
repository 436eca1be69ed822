//! The `record` node: writes chosen topics to an MCAP bag (rosbag2 conventions) while the robot
//! drives. `log_time` is the receive time, `publish_time` the writer's source timestamp.
//!
//! Parameters: `output` (bag path; `{stamp}` is replaced by the start time, ns), `topics` (map of
//! topic → ROS type name; the default records the sensor inputs, odometry, `/cmd_vel` and the
//! Phantom debug topics), `split_size_bytes` and `split_duration_s` (0 = off). Every subscription
//! is best effort, which matches reliable and best-effort publishers alike. SIGINT/SIGTERM finish
//! the bag; a SIGKILL loses at most the open chunk (≤ 1 s of data). Managed (lifecycle): only an
//! active recorder writes. The step (a sample → what the bag holds) is
//! [`phantom_pipelines::record::RecordPipeline`], which `phantom replay --node record` runs on
//! a recording to write the same bag again.
use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{anyhow, bail, Context as _, Result};
use phantom_bag::{
    BagWriter, QosProfile as BagQos, RawTopic, SplitSettings, TopicId, WriterSettings,
};
use phantom_msgs::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use phantom_msgs::{for_each_message_type, RosMessage};
use phantom_pipelines::record::RecordPipeline;
use ros2_client::dds::rustdds::mio1::event::Source;
use ros2_client::ros2::LogLevel;
use ros2_client::Subscription;
use serde::Deserialize;

use crate::dds::RosNode;
use crate::node_loop::{self, Cadence, Cx, Input, LoopSettings, Msg, Received, Served, Taken};
use crate::{params, ros_args::RosArgs};

/// Parameters of `record`.
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordParams {
    /// Output bag; `{stamp}` becomes the start time in ns.
    pub output: String,
    /// Topic → ROS type name to record.
    pub topics: BTreeMap<String, String>,
    /// Split into `<stem>_N.mcap` files of at most this many bytes (0: no split by size).
    pub split_size_bytes: u64,
    /// Split every this many seconds of log time (0: no split by duration).
    pub split_duration_s: f64,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl Default for RecordParams {
    fn default() -> Self {
        let topics = [
            ("/livox/lidar", PointCloud2::TYPE_NAME),
            ("/bno055/imu", Imu::TYPE_NAME),
            ("/dlio/odom_node/odom", Odometry::TYPE_NAME),
            ("/cmd_vel", Twist::TYPE_NAME),
            ("/phantom/status", StringMsg::TYPE_NAME),
            ("/phantom/waypoints", Path::TYPE_NAME),
            // The waypoint node's goals (RViz, Foxglove): its replay takes them as routes.
            ("/goal_pose", PoseStamped::TYPE_NAME),
            // The field node's resumes after a wait: its replay takes them at their times.
            ("/phantom/resume", StringMsg::TYPE_NAME),
            // The twin node's ticks: its replay takes each tick's command from them.
            (crate::twin_node::STATUS_TOPIC, StringMsg::TYPE_NAME),
        ]
        .into_iter()
        .map(|(t, ty)| (t.to_owned(), ty.to_owned()))
        .collect();
        Self {
            output: "phantom_{stamp}.mcap".into(),
            topics,
            split_size_bytes: 0,
            split_duration_s: 0.0,
            use_sim_time: false,
        }
    }
}

/// The QoS profiles a recorded channel says it was offered (every subscription is best effort).
fn recorded_qos() -> [BagQos; 1] {
    [BagQos::sensor_data()]
}

/// The channel the recorder adds for `topic` of `type_name` (what its replay adds too).
pub fn recorded_topic(topic: &str, type_name: &str) -> Result<RawTopic> {
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::TYPE_NAME {
                return Ok(RawTopic::of::<$t>(topic, &recorded_qos())?);
            }
        };
    }
    for_each_message_type!(try_type);
    bail!("{topic}: type {type_name} is not one Phantom can record")
}

/// The bag's layout for `p` (its splits).
pub fn writer_settings(p: &RecordParams) -> WriterSettings {
    WriterSettings {
        split: SplitSettings {
            max_bytes: (p.split_size_bytes > 0).then_some(p.split_size_bytes),
            max_duration_ns: (p.split_duration_s > 0.0)
                .then_some((p.split_duration_s * 1e9) as u64),
        },
        ..WriterSettings::default()
    }
}

/// One recorded topic: a typed subscription whose samples go through the recorder's pipeline
/// ([`RecordPipeline::take`]) into the bag.
trait Recorded {
    fn source(&mut self) -> &mut dyn Source;
    fn drain(
        &mut self,
        writer: &mut BagWriter,
        pipeline: &mut RecordPipeline,
        now_ns: u64,
    ) -> Result<usize>;
    /// Takes what arrived without writing it (the recorder is not active).
    fn discard(&mut self);
}

struct Typed<T: RosMessage> {
    sub: Subscription<T>,
    /// The topic as the parameters name it.
    topic: String,
    id: TopicId,
}

impl<T: RosMessage> Recorded for Typed<T> {
    fn source(&mut self) -> &mut dyn Source {
        &mut self.sub
    }

    fn discard(&mut self) {
        while let Ok(Some(_)) = self.sub.take() {}
    }

    fn drain(
        &mut self,
        writer: &mut BagWriter,
        pipeline: &mut RecordPipeline,
        now_ns: u64,
    ) -> Result<usize> {
        let mut n = 0;
        loop {
            match self.sub.take() {
                Ok(Some((msg, info))) => {
                    let source_ns = info
                        .source_timestamp()
                        .and_then(|t| u64::try_from(t.to_nanos()).ok());
                    let e = pipeline.take(&self.topic, &msg, now_ns, source_ns)?;
                    writer
                        .write_raw(self.id, &e.cdr, e.log_ns, e.publish_ns)
                        .with_context(|| format!("writing {}", self.topic))?;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => {
                    eprintln!(
                        "record: {}: dropped an undecodable message: {e:?}",
                        self.topic
                    );
                    return Ok(n);
                }
            }
        }
    }
}

/// Subscribes to `topic` (remapped to `remapped`) of `type_name` and adds its channel.
fn subscribe(
    ros: &mut RosNode,
    writer: &mut BagWriter,
    (topic, remapped): (&str, &str),
    type_name: &str,
) -> Result<Box<dyn Recorded>> {
    let qos = crate::dds::sensor_qos().history(ros2_client::qos::History::KeepLast { depth: 50 });
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::TYPE_NAME {
                let t = ros.topic::<$t>(remapped, &qos)?;
                let sub = ros
                    .node
                    .create_subscription::<$t>(&t, None)
                    .map_err(|e| anyhow!("{remapped}: {e:?}"))?;
                let id = writer.add_raw_topic(recorded_topic(remapped, type_name)?)?;
                return Ok(Box::new(Typed {
                    sub,
                    topic: topic.to_owned(),
                    id,
                }));
            }
        };
    }
    for_each_message_type!(try_type);
    bail!("{topic}: type {type_name} is not one Phantom can record")
}

/// The recorder as the loop serves it: its bag (made at start, finished on exit) and its
/// typed subscriptions, one per recorded topic, polled by the loop beside the inputs.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct RecordNode {
    path: PathBuf,
    writer: Option<BagWriter>,
    recorded: Vec<Box<dyn Recorded>>,
    /// Messages written so far.
    written: usize,
}

impl Served for RecordNode {
    type Pipeline = RecordPipeline;
    type Params = RecordParams;

    fn inputs(&self) -> Vec<Input> {
        Vec::new()
    }

    fn sources(&mut self) -> Vec<&mut dyn Source> {
        self.recorded.iter_mut().map(|r| r.source()).collect()
    }

    fn take(
        &mut self,
        _: &mut RecordPipeline,
        _: Msg<'_>,
        _: Received,
        _: &mut Cx<'_>,
    ) -> Result<Taken> {
        Ok(Taken::Taken)
    }

    /// On message arrival: every loop pass of an active recorder.
    fn cadence(&self, _: &RecordPipeline) -> Cadence {
        Cadence::EveryWake
    }

    /// What arrived, through the pipeline into the bag.
    fn tick(&mut self, pipeline: &mut RecordPipeline, now_ns: u64, _: &mut Cx<'_>) -> Result<()> {
        if let Some(writer) = self.writer.as_mut() {
            for r in &mut self.recorded {
                self.written += r.drain(writer, pipeline, now_ns)?;
            }
        }
        Ok(())
    }

    /// Only an active recorder writes (a lifecycle manager pauses a recording by
    /// deactivating it).
    fn idle(&mut self) {
        for r in &mut self.recorded {
            r.discard();
        }
    }

    fn apply(&mut self, _: &mut RecordPipeline, _: &RecordParams) -> Result<String, String> {
        Err("a recording's settings are fixed at its start".to_owned())
    }

    fn started(&mut self, _state: &str, _: &mut Cx<'_>) -> Result<Vec<String>> {
        Ok(vec![format!(
            "recording {} topics to {}",
            self.recorded.len(),
            self.path.display()
        )])
    }

    /// The bag finished.
    fn finish(&mut self, _: Option<&RecordPipeline>, ros: &RosNode) -> Result<()> {
        let Some(writer) = self.writer.take() else {
            return Ok(());
        };
        let report = writer.finish()?;
        ros.log(
            LogLevel::Info,
            &format!(
                "recorded {} messages to {}",
                self.written,
                report
                    .files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
        Ok(())
    }
}

/// Runs `record` until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    let args = RosArgs::parse(argv)?;
    let node_name = args
        .node_name
        .clone()
        .unwrap_or_else(|| "record".to_owned());
    let p: RecordParams = params::load("record", &args)?;
    // Served for `ros2 param list/get`; a recording's settings are fixed at its start.
    let served = crate::ros_params::ServedParams {
        runtime: &[],
        validate: |_: &RecordParams| Ok(()),
    };
    // A topic of a type it cannot record fails the recorder at once, naming it.
    let topics = RecordPipeline::new(&p.topics)?.topics().clone();
    let mut make = |_: Option<&RecordParams>| Ok(RecordPipeline::new(&p.topics)?);
    // No `/diagnostics` from the recorder: publishing it from this loop stalled the recorder
    // (every message of a run logged at one instant) whenever an rclpy/Fast DDS peer sent it
    // 520 KB clouds (`dds_under_canopy`); not understood yet, so it reports through its log.
    let settings = LoopSettings {
        node: node_name,
        cmd_vel: None,
        diagnostics: false,
        autostart: params::node_level("record", &args)?.autostart,
    };
    node_loop::serve(&mut make, &p, served, &settings, &args, |ros| {
        let path = PathBuf::from(p.output.replace("{stamp}", &ros.now_ns().to_string()));
        let mut writer = BagWriter::create(&path, writer_settings(&p))
            .with_context(|| format!("creating {}", path.display()))?;
        let mut recorded = Vec::new();
        for (topic, type_name) in &topics {
            let remapped = args.remap(topic);
            recorded.push(subscribe(ros, &mut writer, (topic, &remapped), type_name)?);
        }
        Ok(RecordNode {
            path,
            writer: Some(writer),
            recorded,
            written: 0,
        })
    })
}
