//! The task registry: one [`TaskSpec`] per Stage II task, the one description every list of
//! tasks and every per-task branch of the workspace reads (the command lines' `--task`, the
//! metadata's `phantom.task`, the observation's parts, the node and its bundled model, the
//! route, the inputs the safety filter requires, the mirroring, the demo's goal).
//!
//! A [`Task`] is a handle on its spec, compared by name, so the set is open: a test (or a new
//! task's file) makes one with [`Task::new`] and runs it through the same generic code the
//! three here go through. Nothing matches on tasks; code asks the spec what it needs.
//!
//! Adding a task: its `TaskSpec` here and an entry in [`Task::ALL`]; its rules in training
//! (`phantom_train::tasks`, one file and one entry of its `RULES`); its step in
//! `phantom_pipelines` only for a [`RouteSource`] no pipeline takes yet (every `match` on it
//! then names the places); its node's binary (a new file in `nodes/src/bin/`), params file and
//! model folder (with its row in `tools/tests/bundled_models.rs`).
use std::fmt;
use std::hash::{Hash, Hasher};
use std::str::FromStr;

use phantom_core::safety::SafetyInput;

/// One part of a task's observation (the last command of a conditioned decoder comes after
/// them: it belongs to the decoder, not to the task).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationPart {
    /// The occupancy grid, `channels × cells_x × cells_y` values in [0, 1].
    Grid,
    /// A waypoint in the robot frame (x, y), m.
    Waypoint,
}

/// Which of the nodes' pipelines drives a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeKind {
    /// Cloud + IMU (+ odometry) → occupancy grid → policy → safety
    /// (`phantom_pipelines::grid_policy`, the `phantom::grid_policy_node` nodes).
    GridPolicy,
    /// Odometry + routes → policy → safety (`phantom_pipelines::waypoint_policy`, the
    /// `waypoint` node).
    WaypointPolicy,
}

/// Where the waypoint the policy sees comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RouteSource {
    /// No waypoint: the grid alone says where to go (down the row).
    None,
    /// Routes and goals from topics (`/phantom/waypoints`, `/goal_pose`).
    Topics,
    /// A row-change route (`phantom_core::row_change_route`) fixed by the first odometry
    /// pose (or by the field mission at a row end), each pose advancing it.
    RowChange,
}

/// What a task is, for every part of the workspace that needs to know.
#[derive(Debug)]
pub struct TaskSpec {
    /// The metadata spelling (`phantom.task`), which is also the task's node's name (its
    /// executable and its params section).
    pub name: &'static str,
    /// The command-line spelling (the name, `-` for `_`; the name itself is an alias).
    pub cli_name: &'static str,
    /// One line of `--help`.
    pub help: &'static str,
    /// The observation's parts in order (the last command follows when conditioned).
    pub parts: &'static [ObservationPart],
    /// The pipeline its node runs.
    pub node: NodeKind,
    /// Where its waypoint comes from.
    pub route: RouteSource,
    /// Inputs its node's safety filter requires whatever the params say (the row change's
    /// waypoint is only as fresh as the pose it is expressed in).
    pub required_inputs: &'static [SafetyInput],
    /// Whether a turn to the right runs the left-trained policy mirrored
    /// (`crate::mirror`; the grid must then be centred on the robot's x axis).
    pub mirrored_right: bool,
    /// The bundled model (a folder of `share/phantom/models`) its node runs when the params'
    /// `model_dir` is empty.
    pub bundled_model: &'static str,
    /// Where its episode ends, as `phantom demo` says it was reached.
    pub goal: &'static str,
}

/// A Stage II task: a handle on its [`TaskSpec`], equal by name.
#[derive(Clone, Copy)]
pub struct Task(&'static TaskSpec);

static WAYPOINT: TaskSpec = TaskSpec {
    name: "waypoint",
    cli_name: "waypoint",
    help: "Waypoint following (waypoint in the robot frame)",
    parts: &[ObservationPart::Waypoint],
    node: NodeKind::WaypointPolicy,
    route: RouteSource::Topics,
    required_inputs: &[],
    mirrored_right: false,
    bundled_model: "waypoint",
    goal: "the route's end",
};

static UNDER_CANOPY: TaskSpec = TaskSpec {
    name: "under_canopy",
    cli_name: "under-canopy",
    help: "Under-canopy row following (occupancy grid)",
    parts: &[ObservationPart::Grid],
    node: NodeKind::GridPolicy,
    route: RouteSource::None,
    required_inputs: &[],
    mirrored_right: false,
    // Phantom: the real-scan backbone's model, the best on real scans and in the wide twin
    // (README, "Phantom and VQ-Phantom: the measures").
    bundled_model: "phantom",
    goal: "the end of the row",
};

static ROW_CHANGE: TaskSpec = TaskSpec {
    name: "row_change",
    cli_name: "row-change",
    help: "Row change over canopy (occupancy grid)",
    parts: &[ObservationPart::Grid, ObservationPart::Waypoint],
    node: NodeKind::GridPolicy,
    route: RouteSource::RowChange,
    required_inputs: &[SafetyInput::Odom],
    mirrored_right: true,
    bundled_model: "row_change_vq",
    goal: "the next row",
};

impl Task {
    /// Waypoint following.
    pub const WAYPOINT: Task = Task(&WAYPOINT);
    /// Under-canopy row following.
    pub const UNDER_CANOPY: Task = Task(&UNDER_CANOPY);
    /// Row change over canopy.
    pub const ROW_CHANGE: Task = Task(&ROW_CHANGE);
    /// Every task, in the order the command lines list them.
    pub const ALL: &'static [Task] = &[Task::WAYPOINT, Task::UNDER_CANOPY, Task::ROW_CHANGE];

    /// The task `spec` describes (a task of [`Task::ALL`], or one a test makes).
    pub const fn new(spec: &'static TaskSpec) -> Self {
        Self(spec)
    }

    /// Its description.
    pub fn spec(self) -> &'static TaskSpec {
        self.0
    }

    /// The metadata spelling, and its node's name.
    pub fn as_str(self) -> &'static str {
        self.0.name
    }

    /// Whether its observation has the occupancy grid.
    pub fn has_grid(self) -> bool {
        self.0.parts.contains(&ObservationPart::Grid)
    }

    /// The task of `list` spelled `s` as the metadata (or its node) spells it.
    pub fn parse_in(list: &[Task], s: &str) -> Result<Self, String> {
        list.iter()
            .copied()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| {
                let names: String = list.iter().map(|t| format!(" {}", t.as_str())).collect();
                format!("one of:{names}")
            })
    }

    /// The task of `list` spelled `s` on a command line (its CLI name or its name).
    pub fn from_cli_in(list: &[Task], s: &str) -> Option<Self> {
        list.iter()
            .copied()
            .find(|t| t.0.cli_name == s || t.0.name == s)
    }
}

impl PartialEq for Task {
    fn eq(&self, other: &Self) -> bool {
        self.0.name == other.0.name
    }
}

impl Eq for Task {}

impl Hash for Task {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.0.name.hash(state);
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for Task {
    /// The name in CamelCase (`UnderCanopy`), as the logged arguments have always shown it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for word in self.as_str().split('_') {
            let mut chars = word.chars();
            if let Some(first) = chars.next() {
                write!(f, "{}{}", first.to_ascii_uppercase(), chars.as_str())?;
            }
        }
        Ok(())
    }
}

impl FromStr for Task {
    type Err = String;
    /// The metadata spelling of a task of [`Task::ALL`].
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse_in(Self::ALL, s)
    }
}

#[cfg(feature = "clap")]
mod cli {
    use super::Task;
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};

    impl Task {
        /// Its command-line value: the CLI name, with the name as a hidden alias.
        pub fn possible_value(self) -> PossibleValue {
            let v = PossibleValue::new(self.0.cli_name).help(self.0.help);
            if self.0.name == self.0.cli_name {
                v
            } else {
                v.alias(self.0.name)
            }
        }

        /// A clap value parser taking the tasks of `list` (e.g. [`Task::ALL`]) by their
        /// command-line spellings, and listing them in `--help`.
        pub fn value_parser(list: &'static [Task]) -> impl TypedValueParser<Value = Task> {
            PossibleValuesParser::new(list.iter().map(|t| t.possible_value())).map(move |s| {
                Task::from_cli_in(list, &s).expect("the possible values are the list's")
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spellings_are_the_metadata_and_command_line_ones() {
        let names: Vec<&str> = Task::ALL.iter().map(|t| t.as_str()).collect();
        assert_eq!(names, ["waypoint", "under_canopy", "row_change"]);
        for t in Task::ALL {
            assert_eq!(t.spec().cli_name, t.as_str().replace('_', "-"));
            assert_eq!(t.as_str().parse::<Task>(), Ok(*t));
        }
        assert_eq!(
            "under-canopy".parse::<Task>(),
            Err("one of: waypoint under_canopy row_change".to_string())
        );
        assert_eq!(format!("{:?}", Task::UNDER_CANOPY), "UnderCanopy");
        assert_eq!(format!("{:?}", Task::WAYPOINT), "Waypoint");
        assert_eq!(
            Task::from_cli_in(Task::ALL, "row_change"),
            Some(Task::ROW_CHANGE)
        );
        assert_eq!(
            Task::from_cli_in(Task::ALL, "row-change"),
            Some(Task::ROW_CHANGE)
        );
    }

    /// What the pipelines and the demo rely on: a grid task runs on the grid node, a task
    /// with a waypoint has a route to take it from, and only the topics' routes run on the
    /// waypoint node.
    #[test]
    fn every_spec_is_consistent() {
        for t in Task::ALL {
            let s = t.spec();
            assert_eq!(t.has_grid(), s.node == NodeKind::GridPolicy, "{t}");
            let waypoint = s.parts.contains(&ObservationPart::Waypoint);
            assert_eq!(waypoint, s.route != RouteSource::None, "{t}");
            assert_eq!(
                s.route == RouteSource::Topics,
                s.node == NodeKind::WaypointPolicy,
                "{t}"
            );
            assert!(
                !s.mirrored_right || s.route == RouteSource::RowChange,
                "{t}"
            );
        }
    }
}
