//! Messages the pipelines' unit tests feed: odometry at a state, a route of waypoints.
use phantom_core::expert::RobotState;
use phantom_msgs::{Header, Odometry, Path, PoseStamped, Quaternion, Time};

/// Odometry of `x` (pose and body twist), stamped `t_ns`.
pub(crate) fn odom(x: &RobotState, t_ns: u64) -> Odometry {
    let mut o = Odometry::default();
    o.header.stamp = Time::from_nanos(t_ns);
    o.pose.pose.position.x = x.x_m;
    o.pose.pose.position.y = x.y_m;
    o.pose.pose.orientation = Quaternion::from_yaw(x.theta_rad);
    o.twist.twist.linear.x = x.v_m_s;
    o.twist.twist.angular.z = x.omega_rad_s;
    o
}

/// A route through `points` in `frame`, unstamped (as planners often send them).
pub(crate) fn route(frame: &str, points: &[[f64; 2]]) -> Path {
    Path {
        header: Header {
            frame_id: frame.into(),
            ..Header::default()
        },
        poses: points
            .iter()
            .map(|w| {
                let mut ps = PoseStamped::default();
                ps.pose.position.x = w[0];
                ps.pose.position.y = w[1];
                ps
            })
            .collect(),
    }
}
