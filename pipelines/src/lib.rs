//! The onboard pipelines: each node's pure step, from decoded messages to commands, shared by
//! the robot's nodes (package `phantom`), the workstation's bag replay, demo and simulator
//! (`phantom_tools`) and training's tests. No DDS, no files, no clock, no training: every
//! call takes the time, so a run replays bit for bit.
//!
//! - [`grid_policy`]: cloud → grid → policy → safety (under-canopy, row change).
//! - [`field`]: the field mission over it (rows and the turns between them).
//! - [`waypoint_policy`]: the waypoint follower's policy step.
//! - [`nmpc_expert`]: the NMPC expert's step (odometry and routes in, safe command out).
//! - [`twin`]: the `twin` node's step (commands in, the twin's odometry and IMU out).
//! - [`record`]: the `record` node's step (a received message → what its bag holds).
//! - [`status`]: what a node publishes about a cycle.
//! - [`sensors`]: the odometry, IMU and Livox messages a twin state produces (the `twin`
//!   node, `phantom sim`, `phantom demo`).
pub mod field;
pub mod grid_policy;
pub mod nmpc_expert;
pub mod record;
pub mod sensors;
pub mod status;
#[cfg(test)]
mod test_msgs;
pub mod twin;
pub mod waypoint_policy;

use phantom_core::field_mission::MissionEvent;
use phantom_core::grid::GridError;
use phantom_core::safety::{SafetyFilter, VelocityCommand};
use phantom_msgs::{Imu, OccupancyGrid, Odometry, Path, PointCloud2, PoseStamped};

use grid_policy::{Cycle, InputsSeen, PipelineError};
use status::CycleStatus;

/// One tick of a node's pipeline, as the node loop and the replay take it.
#[derive(Debug)]
pub struct NodeTick {
    /// The cycle (command, safety verdict, policy output, inputs).
    pub cycle: Cycle,
    /// A policy failure, if one happened.
    pub error: Option<PipelineError>,
    /// The status the node publishes (no compute time).
    pub status: CycleStatus,
    /// The field mission's events (none for the other nodes).
    pub events: Vec<MissionEvent>,
}

/// A message a node's pipeline takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeInput {
    /// The Livox cloud (`/livox/lidar`).
    Cloud,
    /// The IMU (`/bno055/imu`).
    Imu,
    /// Odometry (`/dlio/odom_node/odom`).
    Odom,
    /// A route (`/phantom/waypoints`, nav_msgs/Path).
    Path,
    /// A single goal (`/goal_pose`, PoseStamped).
    Goal,
}

/// What the grid nodes take: the cloud (levelled by the IMU sample before it), the IMU and
/// odometry.
pub(crate) const GRID_INPUTS: &[NodeInput] = &[NodeInput::Cloud, NodeInput::Imu, NodeInput::Odom];

/// A node's pipeline (under-canopy, row change, field, waypoint, NMPC expert): what the node
/// and the replay drive, the same way. A pipeline is handed only the inputs its
/// [`NodePipeline::inputs`] lists; the others' methods keep their default (nothing taken).
pub trait NodePipeline {
    /// The inputs this node subscribes to, in the order the live node takes a cycle's
    /// messages (the node's subscriptions are these, and the replay feeds these).
    const INPUTS: &'static [NodeInput];
    /// The inputs without which a recording cannot be replayed (the safety filter's required
    /// inputs come on top).
    fn needs(&self) -> &'static [NodeInput];
    /// A cloud, received at `recv_ns`.
    fn on_cloud(&mut self, _cloud: &PointCloud2, _recv_ns: u64) -> Result<(), PipelineError> {
        Ok(())
    }
    /// An IMU sample.
    fn on_imu(&mut self, _imu: &Imu, _recv_ns: u64) -> Result<(), PipelineError> {
        Ok(())
    }
    /// Odometry.
    fn on_odom(&mut self, odom: &Odometry, recv_ns: u64);
    /// A route (`/phantom/waypoints`).
    fn on_path(&mut self, _path: &Path, _recv_ns: u64) -> Result<(), PipelineError> {
        Ok(())
    }
    /// A single goal (`/goal_pose`).
    fn on_goal(&mut self, _goal: &PoseStamped, _recv_ns: u64) -> Result<(), PipelineError> {
        Ok(())
    }
    /// The live node's receive times of a recorded tick's inputs (replay).
    fn restore_receive_times(&mut self, seen: &InputsSeen);
    /// The latest grid as a debug message (a pipeline without a grid leaves `msg` as it is).
    fn write_grid_msg(&self, _msg: &mut OccupancyGrid) -> Result<(), GridError> {
        Ok(())
    }
    /// The control rate, Hz.
    fn control_rate_hz(&self) -> f32;
    /// The latest latent.
    fn latent(&self) -> &[f32];
    /// The safety filter of the latest command (input ages).
    fn safety(&self) -> &SafetyFilter;
    /// The zero command for shutdown.
    fn stop(&mut self) -> VelocityCommand;
    /// One control tick at `now_ns`.
    fn node_tick(&mut self, now_ns: u64) -> NodeTick;
    /// A person resumed the node at `now_ns` (`/phantom/resume`): what happened (`None`:
    /// nothing to resume; only the field node waits for a person).
    fn resume_at(&mut self, _now_ns: u64) -> Option<Vec<MissionEvent>> {
        None
    }
    /// Extra `/diagnostics` values.
    fn extra_diagnostics(&self) -> Vec<(String, String)> {
        Vec::new()
    }
}

/// An odometry pose as the planar pose the route code uses (x, y, yaw in the odometry frame).
pub(crate) fn planar_pose(p: &phantom_msgs::Pose) -> phantom_core::route::Pose2 {
    phantom_core::route::Pose2 {
        x_m: p.position.x,
        y_m: p.position.y,
        yaw_rad: p.orientation.yaw(),
    }
}
