//! A message read from a bag: its channel, times and CDR payload (shared, not copied).
use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::Arc;

use phantom_msgs::{any, RosMessage};
use serde_json::Value;

use crate::error::BagError;

/// A channel (topic) with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// MCAP channel id.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Schema name: the ROS type (`sensor_msgs/msg/Imu`); empty without a schema.
    pub type_name: String,
    /// Schema encoding (`ros2msg`).
    pub schema_encoding: String,
    /// Schema data (the concatenated definition).
    pub schema_data: Arc<[u8]>,
    /// Message encoding (`cdr`).
    pub message_encoding: String,
    /// Channel metadata (`offered_qos_profiles`, `topic_type_hash`, ...).
    pub metadata: BTreeMap<String, String>,
}

/// One message.
#[derive(Debug, Clone)]
pub struct BagMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// Receive time, ns.
    pub log_time: u64,
    /// Source time, ns.
    pub publish_time: u64,
    /// Per-channel sequence number as written.
    pub sequence: u32,
    pub(crate) buf: Arc<Vec<u8>>,
    pub(crate) range: Range<usize>,
    pub(crate) path: Arc<std::path::Path>,
}

impl BagMessage {
    /// Topic name.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// ROS type name (schema name).
    pub fn type_name(&self) -> &str {
        &self.channel.type_name
    }

    /// The full CDR payload (encapsulation header included).
    pub fn data(&self) -> &[u8] {
        self.buf.get(self.range.clone()).unwrap_or_default()
    }

    /// Decodes as `T`, checking that the channel's schema is `T`.
    pub fn decode<T: RosMessage>(&self) -> Result<T, BagError> {
        if self.channel.type_name != T::TYPE_NAME {
            return Err(BagError::WrongType {
                topic: self.channel.topic.clone(),
                actual: self.channel.type_name.clone(),
                requested: T::TYPE_NAME,
            });
        }
        T::from_cdr(self.data()).map_err(|source| self.decode_error(source))
    }

    /// True when Phantom can decode this message's type.
    pub fn is_supported(&self) -> bool {
        self.channel.message_encoding == "cdr" && any::is_supported(&self.channel.type_name)
    }

    /// Decodes by schema name into JSON with the `.msg` field names; `None` for a type Phantom
    /// does not implement (its raw CDR stays available through [`Self::data`]).
    pub fn to_json(&self) -> Result<Option<Value>, BagError> {
        if self.channel.message_encoding != "cdr" {
            return Ok(None);
        }
        any::decode_to_json(&self.channel.type_name, self.data())
            .map_err(|source| self.decode_error(source))
    }

    fn decode_error(&self, source: phantom_msgs::CdrError) -> BagError {
        BagError::Decode {
            path: self.path.to_path_buf(),
            topic: self.channel.topic.clone(),
            log_time: self.log_time,
            type_name: self.channel.type_name.clone(),
            source: Box::new(source),
        }
    }
}

/// Which messages to read. Empty `topics` means all; times are inclusive, ns.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Filter {
    /// Only these topics (empty: all).
    pub topics: Vec<String>,
    /// Only messages with `log_time >= start_ns`.
    pub start_ns: Option<u64>,
    /// Only messages with `log_time <= end_ns`.
    pub end_ns: Option<u64>,
}

impl Filter {
    /// All messages.
    pub fn all() -> Self {
        Self::default()
    }

    /// Only these topics.
    pub fn topics<S: Into<String>>(topics: impl IntoIterator<Item = S>) -> Self {
        Self {
            topics: topics.into_iter().map(Into::into).collect(),
            ..Self::default()
        }
    }

    /// True when a message on `topic` at `t` passes.
    pub fn accepts_topic(&self, topic: &str) -> bool {
        self.topics.is_empty() || self.topics.iter().any(|t| t == topic)
    }

    /// True when `t` is inside the time range.
    pub fn accepts_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t <= e)
    }

    /// True when `[start, end]` can hold a passing message.
    pub fn overlaps(&self, start: u64, end: u64) -> bool {
        self.start_ns.is_none_or(|s| end >= s) && self.end_ns.is_none_or(|e| start <= e)
    }
}
