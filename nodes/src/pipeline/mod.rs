//! The onboard pipelines: pure glue from decoded messages to commands, shared by the live
//! nodes, bag replay and tests. No DDS, no files, no clock: every call takes the time.
pub mod grid_policy;
pub mod status;
pub mod waypoint_policy;

/// An odometry pose as the planar pose the route code uses (x, y, yaw in the odometry frame).
pub(crate) fn planar_pose(p: &phantom_msgs::Pose) -> phantom_core::route::Pose2 {
    phantom_core::route::Pose2 {
        x_m: p.position.x,
        y_m: p.position.y,
        yaw_rad: p.orientation.yaw(),
    }
}
