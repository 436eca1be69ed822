//! MCAP bags with rosbag2's conventions: write, read, inspect, and survive damage.
//!
//! A bag is what `ros2 bag record -s mcap` writes (Jazzy): profile `ros2`; one schema per
//! type named by its ROS type name, encoding `ros2msg`, data the rosbag2 concatenated
//! definition; one channel per topic, message encoding `cdr` (payloads keep the 4-byte
//! encapsulation header), channel metadata `offered_qos_profiles` (rosbag2's QoS YAML) and
//! `topic_type_hash` (RIHS01); `log_time` = receive time, `publish_time` = source time; zstd
//! chunks; a `rosbag2` metadata record holding `serialized_metadata` and `ROS_DISTRO`.
//!
//! Why a crate of its own rather than a module of `phantom_msgs`: bags need file I/O, zstd and
//! the `mcap` crate, which the message crate (linked into every node and the core's tests)
//! should not carry; and bag tools (recorder, replay, sysid, training datasets) depend on it
//! without depending on each other.
//!
//! - [`BagWriter`] writes typed messages or raw CDR with any schema, split optional.
//! - [`BagReader`] reads in log-time order with topic/time filters, streaming chunk by chunk;
//!   [`ReadMode::Tolerant`] reads a bag whose writer was killed up to its last complete
//!   record and reports what it recovered ([`ReadReport`]).
//! - [`summary::BagSummary`] is what `phantom bag info` prints.
pub mod chunk;
pub mod error;
pub mod message;
pub mod metadata;
pub mod prefetch;
pub mod qos;
pub mod reader;
pub mod scan;
pub mod settings;
pub mod summary;
pub mod writer;

pub use error::BagError;
pub use message::{BagMessage, ChannelInfo, Filter};
pub use qos::QosProfile;
pub use reader::{BagReader, Damage, Messages, ReadMode, ReadReport};
pub use settings::{ChunkCompression, SplitSettings, WriterSettings};
pub use summary::BagSummary;
pub use writer::{BagWriter, RawTopic, TopicId, WriteReport};
