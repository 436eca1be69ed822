//! `/phantom/status`: one JSON object per control tick, the same type for the live node, the
//! demo and the replay's copy, so the replay reads back exactly what the node wrote.
//!
//! Besides the command, a status holds what the tick's decision rested on: the stamp and
//! receive time of the latest cloud, IMU and odometry the pipeline had taken, and which IMU
//! sample levelled the grid. A replay of a recording uses them to feed its pipeline the same
//! messages and judge their ages by the node's receive times, not the recorder's, so bursty or
//! jittery inputs replay bit for bit.
use serde::{Deserialize, Serialize};

use phantom_core::field_mission::FieldStatus;
use phantom_core::route::RouteState;

use super::field::FieldCycle;
use super::grid_policy::{Cycle, InputsSeen};

/// One tick's status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleStatus {
    /// Tick time, ns (ROS time live, bag time in replay).
    pub t_ns: u64,
    /// Stamp of the cloud whose grid the policy saw.
    pub grid_stamp_ns: Option<u64>,
    /// Stamp of the IMU sample whose orientation levelled that grid.
    #[serde(default)]
    pub grid_imu_stamp_ns: Option<u64>,
    /// The policy's (v, ω) before safety, when it ran.
    #[serde(default)]
    pub policy: Option<[f32; 2]>,
    /// The command published (v m/s, ω rad/s).
    pub cmd: [f64; 2],
    /// The safety filter's verdict.
    #[serde(default)]
    pub safety: String,
    /// Compute time of the tick, ms (live only: wall-clock time would make replays differ).
    #[serde(default)]
    pub compute_ms: Option<f64>,
    /// The latest message of each input the tick's decision rested on (absent in recordings
    /// made before the nodes wrote it).
    #[serde(default)]
    pub inputs: Option<InputsSeen>,
    /// The field node only: the mission's phase, row, distance and the reason it is not
    /// driving, if it is not (absent from the other nodes' statuses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<FieldStatus>,
    /// The waypoint node only: progress along its route.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route: Option<RouteStatus>,
    /// The NMPC expert only: the solver's outcome (`None` before any odometry).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// The NMPC expert only: solves that failed since it started.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve_failures: Option<u64>,
}

/// Progress along a route, as `/phantom/status` carries it (`{"state": "following",
/// "index": 1, "distance_m": 0.8}`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "lowercase")]
pub enum RouteStatus {
    /// No route (or no pose yet).
    Idle,
    /// Heading for waypoint `index`, `distance_m` away.
    Following {
        /// Index of the current waypoint.
        index: usize,
        /// Distance to it, m.
        distance_m: f64,
    },
    /// Every waypoint reached.
    Done,
}

impl From<RouteState> for RouteStatus {
    fn from(r: RouteState) -> Self {
        match r {
            RouteState::Idle => Self::Idle,
            RouteState::Following { index, distance_m } => Self::Following { index, distance_m },
            RouteState::Done => Self::Done,
        }
    }
}

impl CycleStatus {
    /// The status of `cycle`, ticked at `t_ns`.
    pub fn of(cycle: &Cycle, t_ns: u64, compute_ms: Option<f64>) -> Self {
        Self {
            t_ns,
            grid_stamp_ns: cycle.grid_stamp_ns,
            grid_imu_stamp_ns: cycle.grid_imu_stamp_ns,
            policy: cycle.policy.map(|o| [o.v_m_s, o.omega_rad_s]),
            cmd: [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            safety: cycle.status.to_string(),
            compute_ms,
            inputs: Some(cycle.inputs),
            field: None,
            route: None,
            solver: None,
            solve_failures: None,
        }
    }

    /// The status of a field pipeline's tick at `t_ns`: its cycle's, and the mission's.
    pub fn of_field(cycle: &FieldCycle, t_ns: u64, compute_ms: Option<f64>) -> Self {
        Self {
            field: Some(cycle.field.clone()),
            ..Self::of(&cycle.cycle, t_ns, compute_ms)
        }
    }

    /// As the JSON text the status topic carries.
    pub fn to_json(&self) -> String {
        // A struct of numbers, strings and options always serializes.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parses a status message's text; `None` for text that is not a status.
    pub fn parse(text: &str) -> Option<Self> {
        serde_json::from_str(text).ok()
    }
}
