//! `nav_msgs`: Odometry, OccupancyGrid with MapMetaData, Path.
use serde::{Deserialize, Serialize};

use super::builtin_interfaces::Time;
use super::geometry_msgs::{Pose, PoseStamped, PoseWithCovariance, TwistWithCovariance};
use super::std_msgs::Header;
use crate::message::ros_message;

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Time and the frame of the pose (e.g. `odom`).
    pub header: Header,
    /// The frame of the twist (e.g. `base_link`).
    pub child_frame_id: String,
    /// Pose estimate.
    pub pose: PoseWithCovariance,
    /// Body velocity estimate.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was loaded.
    pub map_load_time: Time,
    /// Cell size, m/cell.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Pose of cell (0, 0)'s corner in the map frame.
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`: row-major, occupancy 0..100, -1 unknown.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Time and map frame.
    pub header: Header,
    /// Geometry of the grid.
    pub info: MapMetaData,
    /// Cells, row-major starting at (0, 0).
    pub data: Vec<i8>,
}

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    /// Time and frame of the path.
    pub header: Header,
    /// Poses in order.
    pub poses: Vec<PoseStamped>,
}

ros_message!(Odometry, NAV_MSGS__ODOMETRY, "nav_msgs/msg/Odometry");
ros_message!(
    MapMetaData,
    NAV_MSGS__MAPMETADATA,
    "nav_msgs/msg/MapMetaData"
);
ros_message!(
    OccupancyGrid,
    NAV_MSGS__OCCUPANCYGRID,
    "nav_msgs/msg/OccupancyGrid"
);
ros_message!(Path, NAV_MSGS__PATH, "nav_msgs/msg/Path");
