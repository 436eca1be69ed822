//! `geometry_msgs`: vectors, poses and twists, with and without covariance or header.
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

use super::std_msgs::Header;
use crate::message::ros_message;

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`; the default is the identity (w = 1), as in the `.msg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w (scalar) component.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation of `yaw_rad` about z.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let (s, c) = (0.5 * yaw_rad).sin_cos();
        Self {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// Yaw (rotation about z) of this quaternion, rad, in (-π, π].
    pub fn yaw(&self) -> f64 {
        let Self { x, y, z, w } = *self;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Time and frame of the pose.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance over (x, y, z, rot x, rot y, rot z).
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

impl Twist {
    /// A ground robot's twist: forward speed `v_m_s` along x, yaw rate `omega_rad_s` about z,
    /// the rest zero (what `/cmd_vel` carries for a (v, ω)-commanded rover).
    pub fn planar(v_m_s: f64, omega_rad_s: f64) -> Self {
        Self {
            linear: Vector3 {
                x: v_m_s,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: omega_rad_s,
            },
        }
    }
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Time and frame of the twist.
    pub header: Header,
    /// The twist.
    pub twist: Twist,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6×6 covariance over (vx, vy, vz, wx, wy, wz).
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

ros_message!(Vector3, GEOMETRY_MSGS__VECTOR3, "geometry_msgs/msg/Vector3");
ros_message!(Point, GEOMETRY_MSGS__POINT, "geometry_msgs/msg/Point");
ros_message!(
    Quaternion,
    GEOMETRY_MSGS__QUATERNION,
    "geometry_msgs/msg/Quaternion"
);
ros_message!(Pose, GEOMETRY_MSGS__POSE, "geometry_msgs/msg/Pose");
ros_message!(
    PoseStamped,
    GEOMETRY_MSGS__POSESTAMPED,
    "geometry_msgs/msg/PoseStamped"
);
ros_message!(
    PoseWithCovariance,
    GEOMETRY_MSGS__POSEWITHCOVARIANCE,
    "geometry_msgs/msg/PoseWithCovariance"
);
ros_message!(Twist, GEOMETRY_MSGS__TWIST, "geometry_msgs/msg/Twist");
ros_message!(
    TwistStamped,
    GEOMETRY_MSGS__TWISTSTAMPED,
    "geometry_msgs/msg/TwistStamped"
);
ros_message!(
    TwistWithCovariance,
    GEOMETRY_MSGS__TWISTWITHCOVARIANCE,
    "geometry_msgs/msg/TwistWithCovariance"
);
