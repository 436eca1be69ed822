//! `rosgraph_msgs`: Clock, what `/clock` carries for nodes with `use_sim_time`.
use serde::{Deserialize, Serialize};

use super::builtin_interfaces::Time;
use crate::message::ros_message;

/// `rosgraph_msgs/msg/Clock`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    /// The current (simulated or replayed) time.
    pub clock: Time,
}

ros_message!(Clock, ROSGRAPH_MSGS__CLOCK, "rosgraph_msgs/msg/Clock");
