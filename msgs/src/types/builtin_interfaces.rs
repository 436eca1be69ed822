//! `builtin_interfaces`: Time and Duration.
use serde::{Deserialize, Serialize};

use crate::message::ros_message;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch of the clock used.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (saturating at the i32 seconds range).
    pub fn from_nanos(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch; negative seconds give 0.
    pub fn as_nanos(&self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }

    /// Seconds since the epoch as f64.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `builtin_interfaces/msg/Duration`.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Duration {
    /// Whole seconds (may be negative).
    pub sec: i32,
    /// Nanoseconds added to `sec`, `0..1_000_000_000`.
    pub nanosec: u32,
}

ros_message!(
    Time,
    BUILTIN_INTERFACES__TIME,
    "builtin_interfaces/msg/Time"
);
ros_message!(
    Duration,
    BUILTIN_INTERFACES__DURATION,
    "builtin_interfaces/msg/Duration"
);
