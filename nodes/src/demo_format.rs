//! The demonstration bag format, written by the `nmpc_expert` node in the field and by
//! `phantom sim` in the twin, so Stage I reads both with the same code: the topics, the
//! reference message and the QoS each topic is recorded with.
use phantom_bag::{BagError, BagWriter, QosProfile};
use phantom_msgs::{
    Header, Imu, Odometry, Path, Point, Pose, PoseStamped, Quaternion, StringMsg, Time, Twist,
};

/// Topic names of a demonstration bag.
pub mod topics {
    /// The reference the expert follows.
    pub const REFERENCE: &str = "/phantom/reference";
    /// Odometry (odom → base_link).
    pub const ODOM: &str = "/dlio/odom_node/odom";
    /// IMU (orientation and gyro from the twin).
    pub const IMU: &str = "/bno055/imu";
    /// The expert's command.
    pub const CMD_VEL: &str = "/cmd_vel";
    /// One JSON object per episode: expert, config, seed, episode, end.
    pub const EPISODE: &str = "/phantom/episode";
}

fn header(t_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: frame.to_owned(),
    }
}

/// The reference as a nav_msgs/Path in `odom`.
pub fn reference_msg(points: &[[f64; 2]], t_ns: u64) -> Path {
    Path {
        header: header(t_ns, "odom"),
        poses: points
            .iter()
            .map(|p| PoseStamped {
                header: header(t_ns, "odom"),
                pose: Pose {
                    position: Point {
                        x: p[0],
                        y: p[1],
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            })
            .collect(),
    }
}

/// Adds the demonstration topics with the QoS the field recorder offers.
pub fn add_topics(w: &mut BagWriter) -> Result<(), BagError> {
    w.add_topic::<Path>(topics::REFERENCE, &[QosProfile::reliable()])?;
    w.add_topic::<Odometry>(topics::ODOM, &[QosProfile::sensor_data()])?;
    w.add_topic::<Imu>(topics::IMU, &[QosProfile::sensor_data()])?;
    w.add_topic::<Twist>(topics::CMD_VEL, &[QosProfile::reliable()])?;
    w.add_topic::<StringMsg>(topics::EPISODE, &[QosProfile::reliable()])?;
    Ok(())
}
