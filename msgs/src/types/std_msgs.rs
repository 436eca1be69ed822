//! `std_msgs`: Header, Bool, String and Float32MultiArray with its layout.
use serde::{Deserialize, Serialize};

use super::builtin_interfaces::Time;
use crate::message::ros_message;

/// `std_msgs/msg/Header`: acquisition time and coordinate frame.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Header {
    /// Time of acquisition.
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: String,
}

/// `std_msgs/msg/Bool`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Bool {
    /// The value.
    pub data: bool,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Name of the dimension.
    pub label: String,
    /// Number of elements along it.
    pub size: u32,
    /// Stride of this dimension in elements.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// Dimensions, outermost first.
    pub dim: Vec<MultiArrayDimension>,
    /// Padding elements at the front of `data`.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float32MultiArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float32MultiArray {
    /// How `data` is laid out.
    pub layout: MultiArrayLayout,
    /// The elements.
    pub data: Vec<f32>,
}

ros_message!(Header, STD_MSGS__HEADER, "std_msgs/msg/Header");
ros_message!(Bool, STD_MSGS__BOOL, "std_msgs/msg/Bool");
ros_message!(StringMsg, STD_MSGS__STRING, "std_msgs/msg/String");
ros_message!(
    MultiArrayDimension,
    STD_MSGS__MULTIARRAYDIMENSION,
    "std_msgs/msg/MultiArrayDimension"
);
ros_message!(
    MultiArrayLayout,
    STD_MSGS__MULTIARRAYLAYOUT,
    "std_msgs/msg/MultiArrayLayout"
);
ros_message!(
    Float32MultiArray,
    STD_MSGS__FLOAT32MULTIARRAY,
    "std_msgs/msg/Float32MultiArray"
);
