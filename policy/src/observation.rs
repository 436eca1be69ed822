//! What each task's encoder reads: the observation's length, layout and units, the values of
//! the contract's `phantom.obs.*` keys. One definition for the trainer's export and the
//! nodes' contract check, so the two cannot drift apart.
use std::ops::Range;

use crate::contract::GridGeometry;
use crate::task::{ObservationPart, Task};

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

/// One part of an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    Grid,
    Waypoint,
    LastAction,
}

/// The parts of `task`'s observation in order, with their lengths: the one list
/// [`ObservationSpec`] describes and [`ObservationBuilder`] fills.
fn parts(task: Task, grid: &GridGeometry, conditioned: bool) -> Vec<(Part, usize)> {
    let mut parts: Vec<(Part, usize)> = task
        .spec()
        .parts
        .iter()
        .map(|part| match part {
            ObservationPart::Grid => (Part::Grid, grid.len()),
            ObservationPart::Waypoint => (Part::Waypoint, 2),
        })
        .collect();
    if conditioned {
        parts.push((Part::LastAction, 2));
    }
    parts
}

impl ObservationSpec {
    /// The observation of `task`: its spec's parts in order (`TaskSpec::parts`: the waypoint
    /// in the robot frame for waypoint following, the occupancy grid `grid` for under-canopy,
    /// the grid and the next waypoint of the row-change route for the row change), then the
    /// last command when the decoder is conditioned. `grid` is ignored by a task without one.
    pub fn new(task: Task, grid: &GridGeometry, conditioned: bool) -> Self {
        let (c, x, y) = (grid.channels, grid.cells_x, grid.cells_y);
        let parts: Vec<(String, usize, &str)> = parts(task, grid, conditioned)
            .into_iter()
            .map(|(part, len)| match part {
                Part::Grid => (format!("grid[{c}x{x}x{y}]"), len, "grid:occupancy_0_1"),
                Part::Waypoint => ("waypoint[2]".into(), len, "waypoint:m"),
                Part::LastAction => ("last_action[2]".into(), len, "last_action:m_s|rad_s"),
            })
            .collect();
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

/// A task's observation vector, filled part by part where [`ObservationSpec`] places each:
/// the one builder of the nodes, replay, the demo, training and evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationBuilder {
    values: Vec<f32>,
    grid: Range<usize>,
    waypoint: Option<usize>,
    last_action: Option<usize>,
}

impl ObservationBuilder {
    /// An all-zero observation of `task` (grid geometry `grid`, ignored by the waypoint task).
    pub fn new(task: Task, grid: &GridGeometry, conditioned: bool) -> Self {
        let mut at = 0;
        let mut b = Self {
            values: Vec::new(),
            grid: 0..0,
            waypoint: None,
            last_action: None,
        };
        for (part, len) in parts(task, grid, conditioned) {
            match part {
                Part::Grid => b.grid = at..at + len,
                Part::Waypoint => b.waypoint = Some(at),
                Part::LastAction => b.last_action = Some(at),
            }
            at += len;
        }
        b.values = vec![0.0; at];
        b
    }

    /// The observation.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Its length.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether it has no values (never for a task's observation).
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The grid part, to write a grid into (empty for the waypoint task).
    pub fn grid_mut(&mut self) -> &mut [f32] {
        &mut self.values[self.grid.clone()]
    }

    /// Sets the waypoint in the robot frame (m); a task without one ignores it.
    pub fn set_waypoint(&mut self, waypoint: [f32; 2]) {
        if let Some(at) = self.waypoint {
            self.values[at..at + 2].copy_from_slice(&waypoint);
        }
    }

    /// Sets the last command (m/s, rad/s); an unconditioned observation ignores it.
    pub fn set_last_action(&mut self, action: [f32; 2]) {
        if let Some(at) = self.last_action {
            self.values[at..at + 2].copy_from_slice(&action);
        }
    }

    /// Where the grid lies in the observation (empty for the waypoint task).
    pub fn grid_range(&self) -> Range<usize> {
        self.grid.clone()
    }

    /// Index of the waypoint's x (its y follows), when the task has one.
    pub fn waypoint_index(&self) -> Option<usize> {
        self.waypoint
    }

    /// Index of the last command's v (its ω follows), when the observation is conditioned.
    pub fn last_action_index(&self) -> Option<usize> {
        self.last_action
    }

    /// Whether the observation ends with the last command.
    pub fn conditioned(&self) -> bool {
        self.last_action.is_some()
    }

    /// The parts' index ranges in order (grid, waypoint, last action, those present), e.g. to
    /// give each group of a network's inputs an equal share of its first layer.
    pub fn part_ranges(&self) -> Vec<Range<usize>> {
        let mut out: Vec<Range<usize>> = Vec::new();
        if !self.grid.is_empty() {
            out.push(self.grid.clone());
        }
        out.extend(self.waypoint.map(|at| at..at + 2));
        out.extend(self.last_action.map(|at| at..at + 2));
        out.sort_by_key(|r| r.start);
        out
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
        let s = ObservationSpec::new(Task::WAYPOINT, &GRID, true);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (
                4,
                "waypoint[2],last_action[2]",
                "waypoint:m,last_action:m_s|rad_s"
            )
        );
        let s = ObservationSpec::new(Task::UNDER_CANOPY, &GRID, false);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (1728, "grid[3x24x24]", "grid:occupancy_0_1")
        );
        let s = ObservationSpec::new(Task::ROW_CHANGE, &GRID, true);
        assert_eq!(
            (s.len, s.layout.as_str(), s.units.as_str()),
            (
                1732,
                "grid[3x24x24],waypoint[2],last_action[2]",
                "grid:occupancy_0_1,waypoint:m,last_action:m_s|rad_s"
            )
        );
    }

    #[test]
    fn the_builder_fills_the_parts_where_the_spec_places_them() {
        for &task in Task::ALL {
            for conditioned in [false, true] {
                let spec = ObservationSpec::new(task, &GRID, conditioned);
                let mut b = ObservationBuilder::new(task, &GRID, conditioned);
                assert_eq!(b.len(), spec.len, "{task:?}");
                b.grid_mut().fill(0.5);
                b.set_waypoint([1.0, 2.0]);
                b.set_last_action([3.0, 4.0]);
                let v = b.values();
                let grid = if task.has_grid() { GRID.len() } else { 0 };
                assert!(v[..grid].iter().all(|x| *x == 0.5));
                let mut rest = v[grid..].to_vec();
                if task.spec().parts.contains(&ObservationPart::Waypoint) {
                    assert_eq!(rest.drain(..2).collect::<Vec<_>>(), [1.0, 2.0]);
                }
                let want: &[f32] = if conditioned { &[3.0, 4.0] } else { &[] };
                assert_eq!(rest, want, "{task:?} {conditioned}");
                let ranges = b.part_ranges();
                assert_eq!(ranges.len(), spec.layout.split(',').count());
                assert_eq!(ranges.last().map(|r| r.end), Some(spec.len));
            }
        }
    }

    /// A task the registry does not have, its waypoint before its grid: the spec and the
    /// builder place the parts where its spec says, and nothing else needs to know it.
    #[test]
    fn a_new_task_s_parts_are_laid_out_as_its_spec_says() {
        static TOY: crate::TaskSpec = crate::TaskSpec {
            name: "toy",
            cli_name: "toy",
            help: "A test's task",
            parts: &[ObservationPart::Waypoint, ObservationPart::Grid],
            node: crate::NodeKind::GridPolicy,
            route: crate::RouteSource::RowChange,
            required_inputs: &[],
            mirrored_right: false,
            bundled_model: "toy",
            goal: "the toy's goal",
        };
        let toy = Task::new(&TOY);
        let s = ObservationSpec::new(toy, &GRID, true);
        assert_eq!(s.len, 2 + GRID.len() + 2);
        assert_eq!(s.layout, "waypoint[2],grid[3x24x24],last_action[2]");
        let mut b = ObservationBuilder::new(toy, &GRID, true);
        b.set_waypoint([1.0, 2.0]);
        b.grid_mut().fill(0.5);
        b.set_last_action([3.0, 4.0]);
        assert_eq!(b.grid_range(), 2..2 + GRID.len());
        assert_eq!(b.values()[..2], [1.0, 2.0]);
        assert_eq!(b.values()[s.len - 2..], [3.0, 4.0]);
        assert_eq!(b.part_ranges().len(), 3);
    }
}
