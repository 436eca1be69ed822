//! ROS 2 Jazzy interface types for Phantom.
//!
//! Each type is a plain serde struct whose field names are those of its `.msg` file and which
//! serializes to ROS 2 CDR byte for byte as rclpy does (`tests/rclpy_interop.rs` checks every
//! type against `rclpy.serialization`). Each knows its identity through [`RosMessage`]:
//! `TYPE_NAME` (`sensor_msgs/msg/PointCloud2`), the verbatim `.msg` text vendored from the
//! `ros-jazzy-*` wheels (`interfaces/VERSIONS.md`), the rosbag2 concatenated definition used as
//! MCAP schema, and the RIHS01 type hash.
//!
//! Point clouds are read through [`point_cloud::PointCloudView`]: validated once, then fields
//! are read in place.
pub mod any;
pub mod cdr;
pub mod definition;
pub mod interfaces;
pub mod livox_cloud;
pub mod message;
pub mod point_cloud;
pub mod samples;
pub mod types;

pub use cdr::CdrError;
pub use message::RosMessage;
pub use point_cloud::{PointCloudError, PointCloudView};
pub use types::builtin_interfaces::{Duration, Time};
pub use types::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
pub use types::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Twist, TwistStamped,
    TwistWithCovariance, Vector3,
};
pub use types::lifecycle_msgs::{State, Transition, TransitionDescription, TransitionEvent};
pub use types::livox_ros_driver2::{CustomMsg, CustomPoint};
pub use types::nav_msgs::{MapMetaData, OccupancyGrid, Odometry, Path};
pub use types::rosgraph_msgs::Clock;
pub use types::sensor_msgs::{Imu, PointCloud2, PointField};
pub use types::std_msgs::{
    Bool, Float32MultiArray, Header, MultiArrayDimension, MultiArrayLayout, StringMsg,
};
