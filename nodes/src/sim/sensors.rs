//! What the robot's odometry (DLIO) and IMU (BNO055) report for a twin state: the messages
//! `phantom sim`, `phantom demo` and the `twin` node publish or record, built in one place.
use phantom_core::twin::TwinState;
use phantom_msgs::{
    Header, Imu, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist,
    TwistWithCovariance, Vector3,
};

/// Odometry (odom → base_link) of `s` at `t_ns`: pose and body twist, no covariance.
pub fn odometry(s: &TwinState, t_ns: u64) -> Odometry {
    Odometry {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: s.x_m,
                    y: s.y_m,
                    z: 0.0,
                },
                orientation: Quaternion::from_yaw(s.theta_rad),
            },
            covariance: [0.0; 36],
        },
        twist: TwistWithCovariance {
            twist: Twist::planar(s.v_m_s, s.omega_rad_s),
            covariance: [0.0; 36],
        },
    }
}

/// The IMU of `s` at `t_ns`: level orientation with the twin's heading, gyro z, gravity.
pub fn imu(s: &TwinState, t_ns: u64) -> Imu {
    Imu {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "imu_link".into(),
        },
        orientation: Quaternion::from_yaw(s.theta_rad),
        angular_velocity: Vector3 {
            x: 0.0,
            y: 0.0,
            z: s.omega_rad_s,
        },
        linear_acceleration: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 9.80665,
        },
        ..Imu::default()
    }
}
