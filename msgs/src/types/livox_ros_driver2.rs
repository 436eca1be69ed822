//! `livox_ros_driver2`: the Livox driver's own cloud (`xfer_format: 1`).
use serde::{Deserialize, Serialize};

use super::std_msgs::Header;
use crate::message::ros_message;

/// `livox_ros_driver2/msg/CustomPoint`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CustomPoint {
    /// Offset from `CustomMsg::timebase`, ns.
    pub offset_time: u32,
    /// x, m.
    pub x: f32,
    /// y, m.
    pub y: f32,
    /// z, m.
    pub z: f32,
    /// Reflectivity 0..255.
    pub reflectivity: u8,
    /// Livox point tag (return number, noise flags).
    pub tag: u8,
    /// Laser line.
    pub line: u8,
}

/// `livox_ros_driver2/msg/CustomMsg`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CustomMsg {
    /// Time and lidar frame.
    pub header: Header,
    /// Time of the first point, ns.
    pub timebase: u64,
    /// Number of points.
    pub point_num: u32,
    /// Lidar device id.
    pub lidar_id: u8,
    /// Reserved.
    pub rsvd: [u8; 3],
    /// The points.
    pub points: Vec<CustomPoint>,
}

ros_message!(
    CustomPoint,
    LIVOX_ROS_DRIVER2__CUSTOMPOINT,
    "livox_ros_driver2/msg/CustomPoint"
);
ros_message!(
    CustomMsg,
    LIVOX_ROS_DRIVER2__CUSTOMMSG,
    "livox_ros_driver2/msg/CustomMsg"
);
