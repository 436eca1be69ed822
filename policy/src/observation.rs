//! What each task's encoder reads: the observation's length, layout and units, the values of
//! the contract's `phantom.obs.*` keys. One definition for the trainer's export and the
//! nodes' contract check, so the two cannot drift apart.
use crate::contract::{GridGeometry, Task};

/// A task's observation as the contract states it.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationSpec {
    /// Number of floats.
    pub len: usize,
    /// `phantom.obs.layout`, e.g. `grid[3x24x24],waypoint[2],last_action[2]`.
    pub layout: String,
    /// `phantom.obs.units`.
    pub units: String,
}

impl ObservationSpec {
    /// The observation of `task`: the waypoint in the robot frame (waypoint), the occupancy
    /// grid `grid` (under-canopy), the grid and the next waypoint of the row-change route in
    /// the robot frame (row change, `phantom_core::row_change_route`); then the last command
    /// when the decoder is conditioned. `grid` is ignored by the waypoint task.
    pub fn new(task: Task, grid: &GridGeometry, conditioned: bool) -> Self {
        let mut parts: Vec<(String, usize, &str)> = match task {
            Task::Waypoint => vec![("waypoint[2]".into(), 2, "waypoint:m")],
            Task::UnderCanopy | Task::RowChange => {
                let (c, x, y) = (grid.channels, grid.cells_x, grid.cells_y);
                vec![(
                    format!("grid[{c}x{x}x{y}]"),
                    grid.len(),
                    "grid:occupancy_0_1",
                )]
            }
        };
        if task == Task::RowChange {
            parts.push(("waypoint[2]".into(), 2, "waypoint:m"));
        }
        if conditioned {
            parts.push(("last_action[2]".into(), 2, "last_action:m_s|rad_s"));
        }
        let join = |f: &dyn Fn(&(String, usize, &str)) -> String| {
            parts.iter().map(f).collect::<Vec<_>>().join(",")
        };
        Self {
            len: parts.iter().map(|p| p.1).sum(),
            layout: join(&|p| p.0.clone()),
            units: join(&|p| p.2.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: GridGeometry = GridGeometry {
        resolution_m: 0.125,
        cells_x: 24,
        cells_y: 24,
        channels: 3,
    };

    #[test]
    fn each_task_states_its_parts_in_order() {
        let s = ObservationSpec::new(Task::Waypoint, &GRID, true);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (
                4,
                "waypoint[2],last_action[2]",
                "waypoint:m,last_action:m_s|rad_s"
            )
        );
        let s = ObservationSpec::new(Task::UnderCanopy, &GRID, false);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (1728, "grid[3x24x24]", "grid:occupancy_0_1")
        );
        let s = ObservationSpec::new(Task::RowChange, &GRID, true);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (
                1732,
                "grid[3x24x24],waypoint[2],last_action[2]",
                "grid:occupancy_0_1,waypoint:m,last_action:m_s|rad_s"
            )
        );
    }
}
