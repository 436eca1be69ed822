//! What every Phantom message type knows about itself.
use std::fmt::Debug;

use serde::{de::DeserializeOwned, Serialize};

use crate::cdr::{self, CdrError};
use crate::definition::{self, DefinitionError};
use crate::interfaces::InterfaceFile;

/// A ROS 2 interface type with its wire format and its identity.
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + PartialEq + Debug + Send + Sync + 'static
{
    /// Full ROS name, e.g. `sensor_msgs/msg/PointCloud2`.
    const TYPE_NAME: &'static str;
    /// The vendored `.msg` file this type implements.
    const INTERFACE: &'static InterfaceFile;

    /// The `.msg` text, verbatim from the package.
    fn definition() -> &'static str {
        Self::INTERFACE.text
    }

    /// The RIHS01 type hash (`RIHS01_<hex>`).
    fn type_hash() -> &'static str {
        Self::INTERFACE.type_hash
    }

    /// The rosbag2 concatenated definition (MCAP schema data, encoding `ros2msg`).
    fn full_definition() -> Result<String, DefinitionError> {
        definition::concatenated(Self::TYPE_NAME)
    }

    /// A full CDR payload (encapsulation header included).
    fn to_cdr(&self) -> Result<Vec<u8>, CdrError> {
        cdr::encode(Self::TYPE_NAME, self)
    }

    /// Decodes a full CDR payload (encapsulation header included).
    fn from_cdr(payload: &[u8]) -> Result<Self, CdrError> {
        cdr::decode(Self::TYPE_NAME, payload)
    }
}

/// Implements [`RosMessage`] for a struct from its vendored interface constant.
macro_rules! ros_message {
    ($ty:ty, $iface:ident, $name:literal) => {
        impl $crate::message::RosMessage for $ty {
            const TYPE_NAME: &'static str = $name;
            const INTERFACE: &'static $crate::interfaces::InterfaceFile =
                &$crate::interfaces::$iface;
        }
    };
}
pub(crate) use ros_message;
