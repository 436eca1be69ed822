//! What the robot's odometry (DLIO) and IMU (BNO055) report for a twin state: the messages
//! `phantom sim`, `phantom demo` and the `twin` node publish or record, built in one place.
use phantom_core::twin::TwinState;
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{
    Header, Imu, Odometry, Point, PointCloud2, Pose, PoseWithCovariance, Quaternion, Time, Twist,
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

/// The Livox cloud (`livox_frame`, stamped `t_ns`) of the LiDAR emulation's `points`: a point
/// at the origin is a miss, as the Livox driver publishes one, and reflects nothing.
pub fn livox_cloud_of(points: &[[f32; 3]], t_ns: u64) -> PointCloud2 {
    let cloud_points: Vec<LivoxPoint> = points
        .iter()
        .map(|p| LivoxPoint {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: if *p == [0.0; 3] { 0.0 } else { 100.0 },
            tag: 0,
            line: 0,
            timestamp: t_ns as f64,
        })
        .collect();
    let header = Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: "livox_frame".into(),
    };
    livox_cloud(header, &cloud_points)
}
