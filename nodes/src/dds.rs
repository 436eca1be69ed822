//! ROS 2 over DDS (`ros2-client`, pure-Rust RustDDS): context, node, QoS and topics.
//!
//! The only place that knows about DDS. `Context::new()` would ignore `ROS_DOMAIN_ID`, so the
//! domain comes from the environment here, as rcl reads it. The spinner (discovery, parameter
//! services, `/clock`) runs on its own named thread for the node's whole life.
use std::thread::JoinHandle;

use anyhow::{anyhow, Context as _, Result};
use phantom_msgs::{interfaces, RosMessage};
use ros2_client::{
    qos::{Durability, History, Reliability},
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile,
};

use crate::ros_args::{domain_id_from_env, RosArgs};

/// A started node with its spinner.
#[allow(missing_debug_implementations)] // ros2_client::Node is not Debug
pub struct RosNode {
    /// The ros2-client node.
    pub node: Node,
    /// Its DDS domain.
    pub domain_id: u16,
    /// The participant (discovery: `phantom doctor` reads the graph's topics from it).
    context: Context,
    spinner: Option<JoinHandle<()>>,
}

/// Sensor-data QoS (`rmw_qos_profile_sensor_data`): best effort, volatile, keep last 5.
pub fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .history(History::KeepLast { depth: 5 })
}

/// Reliable, volatile, keep last `depth` (what rclpy's default publisher/subscriber use).
pub fn reliable_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

impl RosNode {
    /// Starts node `default_name` (or `__node:=`), in `__ns:=` or `/`, on `ROS_DOMAIN_ID`.
    pub fn start(default_name: &str, args: &RosArgs) -> Result<Self> {
        let domain_id = domain_id_from_env(std::env::var("ROS_DOMAIN_ID").ok().as_deref())
            .map_err(|e| anyhow!(e))?;
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
            .context("creating the DDS participant")?;
        let name = args.node_name.as_deref().unwrap_or(default_name);
        let namespace = args.namespace.as_deref().unwrap_or("/");
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| anyhow!("node name {namespace}/{name}: {e:?}"))?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(true))
            .map_err(|e| anyhow!("creating node {name}: {e:?}"))?;
        let spinner = node.spinner().map_err(|e| anyhow!("node spinner: {e:?}"))?;
        let handle = std::thread::Builder::new()
            .name(format!("{name}-spinner"))
            .spawn(move || {
                if let Err(e) = futures::executor::block_on(spinner.spin()) {
                    eprintln!("spinner stopped: {e:?}");
                }
            })
            .context("starting the spinner thread")?;
        Ok(Self {
            node,
            domain_id,
            context,
            spinner: Some(handle),
        })
    }

    /// A topic of message type `T` named `name` (already remapped by the caller).
    pub fn topic<T: RosMessage>(
        &self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic> {
        let (package, type_name) = interfaces::split_type_name(T::TYPE_NAME)
            .ok_or_else(|| anyhow!("bad type name {}", T::TYPE_NAME))?;
        let topic_name = Name::parse(name).map_err(|e| anyhow!("topic name {name:?}: {e:?}"))?;
        self.node
            .create_topic(&topic_name, MessageTypeName::new(package, type_name), qos)
            .map_err(|e| anyhow!("topic {name}: {e:?}"))
    }

    /// The DDS participant the node runs in.
    pub fn context(&self) -> &Context {
        &self.context
    }

    /// ROS time now, ns (the node's clock: wall time, or `/clock` with `use_sim_time`).
    pub fn now_ns(&self) -> u64 {
        u64::try_from(self.node.time_now().to_nanos()).unwrap_or(0)
    }

    /// Logs to stderr and `/rosout`.
    pub fn log(&self, level: ros2_client::ros2::LogLevel, msg: &str) {
        eprintln!("[{level:?}] [{}]: {msg}", self.node.fully_qualified_name());
        ros2_client::rosout!(self.node, level, "{}", msg);
    }
}

impl Drop for RosNode {
    fn drop(&mut self) {
        self.node.stop_spinner();
        if let Some(h) = self.spinner.take() {
            let _ = h.join();
        }
    }
}

impl RosNode {
    /// A subscription to `name` (already remapped) with `qos`.
    pub fn subscribe<T: RosMessage>(
        &mut self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::Subscription<T>> {
        let topic = self.topic::<T>(name, qos)?;
        self.node
            .create_subscription::<T>(&topic, None)
            .map_err(|e| anyhow!("subscribing to {name}: {e:?}"))
    }

    /// A publisher on `name` (already remapped) with `qos`.
    pub fn publisher<T: RosMessage>(
        &mut self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::Publisher<T>> {
        let topic = self.topic::<T>(name, qos)?;
        self.node
            .create_publisher::<T>(&topic, None)
            .map_err(|e| anyhow!("publishing on {name}: {e:?}"))
    }
}
