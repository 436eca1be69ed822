//! The `record` node's step: a received message → what the bag holds for it.
//!
//! The recorder's typed subscription decodes each sample; the bag gets it re-encoded as CDR
//! (lossless for the supported types, the only ones it can decode), logged at the receive
//! time and published at the sample's source timestamp (the receive time when the sample has
//! none). A replay hands the same step a recorded payload, decoded as the subscription would
//! decode it, with the recorded times as the receive and source times: "the recorder's bag
//! from the same inputs".
use std::collections::BTreeMap;

use phantom_msgs::cdr::CdrError;
use phantom_msgs::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use phantom_msgs::{for_each_message_type, RosMessage};

/// Why the recorder cannot take a topic or a message.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A topic of a type Phantom has no decoder for.
    #[error("{topic}: type {type_name} is not one Phantom can record (supported: {supported})")]
    Unsupported {
        /// The topic.
        topic: String,
        /// Its type.
        type_name: String,
        /// The supported types, comma-separated.
        supported: String,
    },
    /// A payload that does not decode (or encode) as its type.
    #[error("{topic}: {source}")]
    Cdr {
        /// The topic.
        topic: String,
        /// What was wrong.
        source: CdrError,
    },
}

/// One message as the recorder writes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// The CDR payload (encapsulation header included).
    pub cdr: Vec<u8>,
    /// Log time: the receive time, ns.
    pub log_ns: u64,
    /// Publish time: the sample's source timestamp, else the receive time, ns.
    pub publish_ns: u64,
}

/// The recorder's pipeline: its topics (topic → ROS type name, in the order it subscribes and
/// adds their channels) and a count of what it took.
#[derive(Debug, Clone)]
pub struct RecordPipeline {
    topics: BTreeMap<String, String>,
    taken: u64,
}

impl RecordPipeline {
    /// A recorder of `topics`; a type without a decoder is refused, naming the topic.
    pub fn new(topics: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        for (topic, type_name) in topics {
            if !phantom_msgs::any::is_supported(type_name) {
                return Err(RecordError::Unsupported {
                    topic: topic.clone(),
                    type_name: type_name.clone(),
                    supported: phantom_msgs::any::supported_type_names().join(", "),
                });
            }
        }
        Ok(Self {
            topics: topics.clone(),
            taken: 0,
        })
    }

    /// The topics and their types, in subscription order.
    pub fn topics(&self) -> &BTreeMap<String, String> {
        &self.topics
    }

    /// Messages taken so far.
    pub fn taken(&self) -> u64 {
        self.taken
    }

    /// A decoded sample of `topic`, received at `recv_ns`, with its source timestamp.
    pub fn take<T: RosMessage>(
        &mut self,
        topic: &str,
        msg: &T,
        recv_ns: u64,
        source_ns: Option<u64>,
    ) -> Result<Entry, RecordError> {
        let cdr = msg.to_cdr().map_err(|source| RecordError::Cdr {
            topic: topic.to_owned(),
            source,
        })?;
        self.taken += 1;
        Ok(Entry {
            cdr,
            log_ns: recv_ns,
            publish_ns: source_ns.unwrap_or(recv_ns),
        })
    }

    /// A CDR payload of `topic`, decoded as the recorder's subscription of the topic's type
    /// decodes a sample, then taken as [`RecordPipeline::take`] takes it. `None`: the
    /// recorder does not record `topic`.
    pub fn take_cdr(
        &mut self,
        topic: &str,
        payload: &[u8],
        recv_ns: u64,
        source_ns: Option<u64>,
    ) -> Option<Result<Entry, RecordError>> {
        let type_name = self.topics.get(topic)?.clone();
        macro_rules! try_type {
            ($t:ty) => {
                if type_name == <$t as RosMessage>::TYPE_NAME {
                    return Some(match <$t>::from_cdr(payload) {
                        Ok(msg) => self.take(topic, &msg, recv_ns, source_ns),
                        Err(source) => Err(RecordError::Cdr {
                            topic: topic.to_owned(),
                            source,
                        }),
                    });
                }
            };
        }
        for_each_message_type!(try_type);
        // `new` took only supported types.
        Some(Err(RecordError::Unsupported {
            topic: topic.to_owned(),
            type_name,
            supported: phantom_msgs::any::supported_type_names().join(", "),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topics() -> BTreeMap<String, String> {
        [
            ("/cmd_vel", Twist::TYPE_NAME),
            ("/bno055/imu", Imu::TYPE_NAME),
        ]
        .into_iter()
        .map(|(a, b)| (a.to_owned(), b.to_owned()))
        .collect()
    }

    #[test]
    fn a_recorded_payload_is_taken_again_byte_for_byte() {
        let mut r = RecordPipeline::new(&topics()).expect("recorder");
        let live = r
            .take("/cmd_vel", &Twist::planar(0.25, -0.5), 10, Some(7))
            .expect("entry");
        assert_eq!((live.log_ns, live.publish_ns), (10, 7));
        let again = r
            .take_cdr("/cmd_vel", &live.cdr, 10, Some(7))
            .expect("recorded topic")
            .expect("entry");
        assert_eq!(again, live);
        assert_eq!(r.taken(), 2);
    }

    #[test]
    fn without_a_source_time_the_publish_time_is_the_receive_time() {
        let mut r = RecordPipeline::new(&topics()).expect("recorder");
        let e = r
            .take("/bno055/imu", &Imu::default(), 42, None)
            .expect("entry");
        assert_eq!(e.publish_ns, 42);
    }

    #[test]
    fn unrecorded_topics_bad_payloads_and_unknown_types_are_named() {
        let mut r = RecordPipeline::new(&topics()).expect("recorder");
        assert!(r.take_cdr("/other", &[0, 1, 0, 0], 1, None).is_none());
        let bad = r.take_cdr("/bno055/imu", &[0, 1, 0, 0, 1], 1, None);
        let e = bad.expect("recorded topic").expect_err("short payload");
        assert!(e.to_string().starts_with("/bno055/imu: "), "{e}");
        let mut unknown = topics();
        unknown.insert("/x".into(), "pkg/msg/Nope".into());
        let e = RecordPipeline::new(&unknown).expect_err("unknown type");
        assert!(e.to_string().contains("/x: type pkg/msg/Nope"), "{e}");
    }
}
