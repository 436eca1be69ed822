//! ROS 2 over DDS (`ros2-client`, pure-Rust RustDDS): context, node, QoS and topics.
//!
//! The only place that knows about DDS. `Context::new()` would ignore `ROS_DOMAIN_ID`, so the
//! domain comes from the environment here, as rcl reads it. The spinner (discovery, parameter
//! services, `/clock`) runs on its own named thread for the node's whole life.
use std::net::{IpAddr, Ipv4Addr};
use std::thread::JoinHandle;

use anyhow::{anyhow, Context as _, Result};
use phantom_msgs::{interfaces, RosMessage};
use ros2_client::dds::rustdds::{
    policy::ResourceLimits, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder, TopicKind,
};
use ros2_client::{
    qos::{Durability, History, Reliability},
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile,
};

use crate::ros_args::{domain_id_from_env, RosArgs};

/// A started node with its spinner.
#[allow(missing_debug_implementations)] // ros2_client::Node is not Debug
pub struct RosNode {
    /// The ros2-client node.
    pub node: Node,
    /// Its DDS domain.
    pub domain_id: u16,
    /// Its name (relative topic names resolve in its namespace).
    node_name: NodeName,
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

/// One IPv4 address of an interface that is up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalAddress {
    /// The address.
    pub ip: Ipv4Addr,
    /// Whether its interface is the loopback.
    pub loopback: bool,
}

/// The addresses the participant advertises as its unicast locators, or `None` for RustDDS's
/// default (every IPv4 address, loopback included).
///
/// The default makes every same-host peer deliver each sample twice, to `127.0.0.1` and to the
/// LAN address (Fast DDS sends to every unicast locator a reader announces; both land on the
/// same socket). For a 520 KB cloud in fragments, the second copy's late fragments also start
/// a new reassembly that never completes and is kept for RustDDS's 10 s fragment timeout: one
/// cloud of memory per cloud received, and twice the receive work. So, as Fast DDS itself does:
/// the non-loopback addresses (one route per peer, on the same host the kernel delivers a LAN
/// address over loopback), loopback alone with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` or
/// `ROS_LOCALHOST_ONLY=1`, and the default when there is no other interface.
pub fn advertised_networks(
    interfaces: &[LocalAddress],
    discovery_range: Option<&str>,
    localhost_only: Option<&str>,
) -> Option<Vec<IpAddr>> {
    let localhost = discovery_range.is_some_and(|r| r.eq_ignore_ascii_case("localhost"))
        || (discovery_range.is_none() && localhost_only == Some("1"));
    if localhost {
        return Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    let lan: Vec<IpAddr> = interfaces
        .iter()
        .filter(|a| !a.loopback)
        .map(|a| IpAddr::V4(a.ip))
        .collect();
    (!lan.is_empty()).then_some(lan)
}

/// `qos` as RustDDS policies, with resource limits equal to a keep-last depth.
///
/// RustDDS keeps every received sample of a topic in its topic cache until the cache holds
/// `resource_limits.max_samples` of them, 64 when the QoS has no limits (ros2-client's profiles
/// never set them), whatever the history depth: for the 520 KB cloud that was 64 × 520 KB of
/// old clouds, most of the node's memory in the DDS benchmark. With the limit equal to the
/// depth, the cache holds what the history promises and no more.
pub fn bounded_qos(qos: &QosProfile) -> QosPolicies {
    let policies = QosPolicies::from(qos);
    match qos.history {
        History::KeepLast { depth } => {
            let depth = i32::try_from(depth.max(1)).unwrap_or(i32::MAX);
            policies.modify_by(
                &QosPolicyBuilder::new()
                    .resource_limits(ResourceLimits {
                        max_samples: depth,
                        max_instances: 1,
                        max_samples_per_instance: depth,
                    })
                    .build(),
            )
        }
        History::KeepAll => policies,
    }
}

/// A writer's policies: `qos` with a send window of [`WRITER_WINDOW`] samples.
///
/// In RustDDS a writer's `resource_limits.max_samples` is its reliable send window, the
/// unacknowledged samples it may have in flight, and it inherits the topic's. With the
/// reader-side limit of [`bounded_qos`] (the history depth, 10) a 10 Hz publisher stalls
/// whenever a reader's acknowledgements lag a second (a loaded machine, a busy Wi-Fi link),
/// and its writes fail with `WouldBlock`. The history depth still bounds what it keeps.
pub fn writer_qos(qos: &QosProfile) -> QosPolicies {
    QosPolicies::from(qos).modify_by(
        &QosPolicyBuilder::new()
            .resource_limits(ResourceLimits {
                max_samples: WRITER_WINDOW,
                max_instances: 1,
                max_samples_per_instance: WRITER_WINDOW,
            })
            .build(),
    )
}

/// Unacknowledged samples a writer may have in flight: 25 s of a 10 Hz topic, so a reader
/// that stops acknowledging for a while back-pressures the writer (a bag replayed as reliable
/// 520 KB clouds holds at most 130 MB) instead of growing it without bound.
pub const WRITER_WINDOW: i32 = 256;

impl RosNode {
    /// Starts node `default_name` (or `__node:=`), in `__ns:=` or `/`, on `ROS_DOMAIN_ID`.
    pub fn start(default_name: &str, args: &RosArgs) -> Result<Self> {
        Self::start_with(default_name, args, NodeOptions::new().enable_rosout(true))
    }

    /// As [`RosNode::start`], with `options` (declared parameters and their validator:
    /// [`crate::ros_params::node_options`]).
    pub fn start_with(default_name: &str, args: &RosArgs, options: NodeOptions) -> Result<Self> {
        let domain_id = domain_id_from_env(std::env::var("ROS_DOMAIN_ID").ok().as_deref())
            .map_err(|e| anyhow!(e))?;
        let interfaces: Vec<LocalAddress> = netdev::get_interfaces()
            .iter()
            .filter(|i| i.is_up())
            .flat_map(|i| {
                i.ipv4.iter().map(|net| LocalAddress {
                    ip: net.addr(),
                    loopback: i.is_loopback(),
                })
            })
            .collect();
        let range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").ok();
        let localhost_only = std::env::var("ROS_LOCALHOST_ONLY").ok();
        let mut participant = DomainParticipantBuilder::new(domain_id);
        if let Some(networks) =
            advertised_networks(&interfaces, range.as_deref(), localhost_only.as_deref())
        {
            participant = participant.with_only_networks(networks);
        }
        let context = participant
            .build()
            .map_err(anyhow::Error::from)
            .and_then(|dp| Context::from_domain_participant(dp).map_err(anyhow::Error::from))
            .context("creating the DDS participant")?;
        let name = args.node_name.as_deref().unwrap_or(default_name);
        let namespace = args.namespace.as_deref().unwrap_or("/");
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| anyhow!("node name {namespace}/{name}: {e:?}"))?;
        let mut node = context
            .new_node(node_name.clone(), options)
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
            node_name,
            context,
            spinner: Some(handle),
        })
    }

    /// A topic of message type `T` named `name` (already remapped by the caller).
    ///
    /// Created on the participant rather than through `Node::create_topic` so that its QoS can
    /// carry resource limits (see [`bounded_qos`]); the DDS name is the one ros2-client gives.
    pub fn topic<T: RosMessage>(
        &self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic> {
        self.topic_with::<T>(name, &bounded_qos(qos))
    }

    /// A topic of message type `T` named `name` with DDS policies `policies`.
    fn topic_with<T: RosMessage>(
        &self,
        name: &str,
        policies: &QosPolicies,
    ) -> Result<ros2_client::dds::rustdds::Topic> {
        let (package, type_name) = interfaces::split_type_name(T::TYPE_NAME)
            .ok_or_else(|| anyhow!("bad type name {}", T::TYPE_NAME))?;
        let topic_name = Name::parse(name).map_err(|e| anyhow!("topic name {name:?}: {e:?}"))?;
        self.context
            .domain_participant()
            .create_topic(
                topic_name.to_dds_name("rt", &self.node_name, ""),
                MessageTypeName::new(package, type_name).dds_msg_type(),
                policies,
                TopicKind::NoKey,
            )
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

    /// A publisher on `name` (already remapped) with `qos` (a writer's window: [`writer_qos`]).
    pub fn publisher<T: RosMessage>(
        &mut self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::Publisher<T>> {
        let topic = self.topic_with::<T>(name, &writer_qos(qos))?;
        self.node
            .create_publisher::<T>(&topic, None)
            .map_err(|e| anyhow!("publishing on {name}: {e:?}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LO: LocalAddress = LocalAddress {
        ip: Ipv4Addr::LOCALHOST,
        loopback: true,
    };
    const LAN: LocalAddress = LocalAddress {
        ip: Ipv4Addr::new(192, 168, 1, 7),
        loopback: false,
    };

    #[test]
    fn advertises_the_lan_address_not_loopback_too() {
        assert_eq!(
            advertised_networks(&[LO, LAN], None, None),
            Some(vec![IpAddr::V4(LAN.ip)])
        );
        assert_eq!(
            advertised_networks(&[LO, LAN], Some("SUBNET"), None),
            Some(vec![IpAddr::V4(LAN.ip)])
        );
    }

    #[test]
    fn localhost_range_advertises_loopback_only() {
        let lo = Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        assert_eq!(advertised_networks(&[LO, LAN], Some("LOCALHOST"), None), lo);
        assert_eq!(advertised_networks(&[LO, LAN], None, Some("1")), lo);
        // The newer variable wins over the deprecated one, as in rcl.
        assert_eq!(
            advertised_networks(&[LO, LAN], Some("SUBNET"), Some("1")),
            Some(vec![IpAddr::V4(LAN.ip)])
        );
    }

    #[test]
    fn loopback_only_machine_keeps_the_default() {
        assert_eq!(advertised_networks(&[LO], None, None), None);
    }

    #[test]
    fn resource_limits_follow_the_depth() {
        let q = bounded_qos(&sensor_qos());
        let limits = q.resource_limits().expect("limits");
        assert_eq!(
            (limits.max_samples, limits.max_samples_per_instance),
            (5, 5)
        );
    }
}
