//! Expert demonstrations in the twin: the experts that drive the robot in the field (NMPC
//! waypoint follower, row-change heuristic) run against the twin, and each episode is written
//! to a bag in exactly the format the `nmpc_expert` node records (`/phantom/reference` Path,
//! `/dlio/odom_node/odom` Odometry, `/bno055/imu` Imu, `/cmd_vel` Twist, `/phantom/episode`
//! String with the expert and its configuration), so Stage I reads simulated and field
//! demonstrations with the same code.
pub mod episode;
pub mod field_drive;
pub mod record;
pub mod scenario;
