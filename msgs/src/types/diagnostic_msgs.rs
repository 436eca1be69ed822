//! `diagnostic_msgs`: DiagnosticArray of DiagnosticStatus with its KeyValue pairs.
use serde::{Deserialize, Serialize};

use super::std_msgs::Header;
use crate::message::ros_message;

/// `diagnostic_msgs/msg/KeyValue`: one labelled value of a status.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct KeyValue {
    /// What to label this value when viewing.
    pub key: String,
    /// The value, as text.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`: the status of one component.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// One of the level constants below (`byte` on the wire).
    pub level: u8,
    /// What the test or component reporting is.
    pub name: String,
    /// A description of the status.
    pub message: String,
    /// A hardware-unique string.
    pub hardware_id: String,
    /// Values associated with the status.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// `byte OK=0`.
    pub const OK: u8 = 0;
    /// `byte WARN=1`.
    pub const WARN: u8 = 1;
    /// `byte ERROR=2`.
    pub const ERROR: u8 = 2;
    /// `byte STALE=3`.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`: the statuses reported at one time.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Time of the report.
    pub header: Header,
    /// The components reported on.
    pub status: Vec<DiagnosticStatus>,
}

ros_message!(
    KeyValue,
    DIAGNOSTIC_MSGS__KEYVALUE,
    "diagnostic_msgs/msg/KeyValue"
);
ros_message!(
    DiagnosticStatus,
    DIAGNOSTIC_MSGS__DIAGNOSTICSTATUS,
    "diagnostic_msgs/msg/DiagnosticStatus"
);
ros_message!(
    DiagnosticArray,
    DIAGNOSTIC_MSGS__DIAGNOSTICARRAY,
    "diagnostic_msgs/msg/DiagnosticArray"
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::RosMessage;

    #[test]
    fn level_constants_are_those_of_the_msg_text() {
        let text = DiagnosticStatus::definition();
        for (name, value) in [
            ("OK", DiagnosticStatus::OK),
            ("WARN", DiagnosticStatus::WARN),
            ("ERROR", DiagnosticStatus::ERROR),
            ("STALE", DiagnosticStatus::STALE),
        ] {
            let line = format!("byte {name}={value}");
            assert!(text.lines().any(|l| l == line), "no `{line}` in the .msg");
        }
    }
}
