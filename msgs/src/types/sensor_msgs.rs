//! `sensor_msgs`: PointField, PointCloud2 and Imu.
use serde::{Deserialize, Serialize};

use super::geometry_msgs::{Quaternion, Vector3};
use super::std_msgs::Header;
use crate::message::ros_message;

/// `sensor_msgs/msg/PointField`: one named channel of a point in a PointCloud2.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PointField {
    /// Channel name (`x`, `intensity`, ...).
    pub name: String,
    /// Byte offset of the channel within a point.
    pub offset: u32,
    /// One of the datatype constants below.
    pub datatype: u8,
    /// Elements in the channel (1 for a scalar).
    pub count: u32,
}

impl PointField {
    /// `int8`.
    pub const INT8: u8 = 1;
    /// `uint8`.
    pub const UINT8: u8 = 2;
    /// `int16`.
    pub const INT16: u8 = 3;
    /// `uint16`.
    pub const UINT16: u8 = 4;
    /// `int32`.
    pub const INT32: u8 = 5;
    /// `uint32`.
    pub const UINT32: u8 = 6;
    /// `float32`.
    pub const FLOAT32: u8 = 7;
    /// `float64`.
    pub const FLOAT64: u8 = 8;

    /// Size in bytes of one element of `datatype`, or `None` for an unknown datatype.
    pub fn datatype_size(datatype: u8) -> Option<usize> {
        match datatype {
            Self::INT8 | Self::UINT8 => Some(1),
            Self::INT16 | Self::UINT16 => Some(2),
            Self::INT32 | Self::UINT32 | Self::FLOAT32 => Some(4),
            Self::FLOAT64 => Some(8),
            _ => None,
        }
    }
}

/// `sensor_msgs/msg/PointCloud2`: a cloud as a binary blob described by `fields`.
///
/// Read it through [`PointCloud2::view`] (see [`crate::point_cloud`]), which validates the
/// layout once and then reads fields without copying.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PointCloud2 {
    /// Acquisition time and sensor frame.
    pub header: Header,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Channels of each point.
    pub fields: Vec<PointField>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points, `row_step × height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
    /// True when no point is invalid.
    pub is_dense: bool,
}

/// `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Time and IMU frame.
    pub header: Header,
    /// Orientation estimate.
    pub orientation: Quaternion,
    /// Row-major 3×3 covariance about x, y, z; `[0] = -1` means no orientation estimate.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3,
    /// Row-major 3×3 covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Linear acceleration, m/s².
    pub linear_acceleration: Vector3,
    /// Row-major 3×3 covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

ros_message!(
    PointField,
    SENSOR_MSGS__POINTFIELD,
    "sensor_msgs/msg/PointField"
);
ros_message!(
    PointCloud2,
    SENSOR_MSGS__POINTCLOUD2,
    "sensor_msgs/msg/PointCloud2"
);
ros_message!(Imu, SENSOR_MSGS__IMU, "sensor_msgs/msg/Imu");
