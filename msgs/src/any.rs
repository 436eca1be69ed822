//! Decoding by ROS type name, for tools that meet types at run time (bag echo, replay).
use serde_json::Value;

use crate::cdr::CdrError;
use crate::message::RosMessage;
use crate::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};

/// Calls `$m!(Type)` for every message type Phantom implements.
#[macro_export]
macro_rules! for_each_message_type {
    ($m:ident) => {
        $m!(Time);
        $m!(Duration);
        $m!(Header);
        $m!(Bool);
        $m!(StringMsg);
        $m!(MultiArrayDimension);
        $m!(MultiArrayLayout);
        $m!(Float32MultiArray);
        $m!(Vector3);
        $m!(Point);
        $m!(Quaternion);
        $m!(Pose);
        $m!(PoseStamped);
        $m!(PoseWithCovariance);
        $m!(Twist);
        $m!(TwistStamped);
        $m!(TwistWithCovariance);
        $m!(PointField);
        $m!(PointCloud2);
        $m!(Imu);
        $m!(Odometry);
        $m!(MapMetaData);
        $m!(OccupancyGrid);
        $m!(Path);
        $m!(CustomPoint);
        $m!(CustomMsg);
        $m!(Clock);
        $m!(KeyValue);
        $m!(DiagnosticStatus);
        $m!(DiagnosticArray);
        $m!(State);
        $m!(Transition);
        $m!(TransitionDescription);
        $m!(TransitionEvent);
    };
}

/// Every supported type name (`pkg/msg/Name`).
pub fn supported_type_names() -> Vec<&'static str> {
    let mut names = Vec::new();
    macro_rules! push {
        ($t:ty) => {
            names.push(<$t as RosMessage>::TYPE_NAME)
        };
    }
    for_each_message_type!(push);
    names
}

/// True when `type_name` is one of the supported types.
pub fn is_supported(type_name: &str) -> bool {
    supported_type_names().contains(&type_name)
}

/// Decodes a CDR payload of `type_name` into JSON with the `.msg` field names.
///
/// Returns `Ok(None)` for a type Phantom does not implement. Non-finite floats become `null`
/// (JSON has no NaN); `uint8[]` blobs become arrays of numbers.
pub fn decode_to_json(type_name: &str, payload: &[u8]) -> Result<Option<Value>, CdrError> {
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::TYPE_NAME {
                let msg = <$t>::from_cdr(payload)?;
                return Ok(Some(serde_json::to_value(&msg).map_err(|e| {
                    CdrError::Malformed {
                        type_name: <$t as RosMessage>::TYPE_NAME,
                        detail: e.to_string(),
                    }
                })?));
            }
        };
    }
    for_each_message_type!(try_type);
    Ok(None)
}
