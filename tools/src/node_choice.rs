//! The nodes the command line names (`replay --node`, `doctor --mode`, `demo --task`): the
//! node of each task of the registry ([`Task::ALL`]), and the two that are no one task's.
//! Each command's list derives from the registry, so a new task is on it without an edit here.
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use phantom_policy::Task;

/// A node a command runs or checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeChoice {
    /// The node of a task (its name is the task's).
    Task(Task),
    /// The NMPC expert (odometry and routes).
    NmpcExpert,
    /// The field node: the under-canopy and row-change policies under the field mission.
    Field,
    /// The twin (commands in, odometry and IMU out).
    Twin,
    /// The recorder (its bag again from its inputs).
    Record,
}

/// How a command spells the nodes it lists (either is accepted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spelling {
    /// The command-line spelling (`under-canopy`), the node's name an alias.
    Cli,
    /// The node's name (`under_canopy`), the command-line spelling an alias.
    Node,
}

impl NodeChoice {
    /// The node's name (its executable and params section).
    pub fn name(self) -> &'static str {
        match self {
            Self::Task(t) => t.as_str(),
            Self::NmpcExpert => "nmpc_expert",
            Self::Field => "field",
            Self::Twin => "twin",
            Self::Record => "record",
        }
    }

    fn names_and_help(self) -> (&'static str, &'static str, &'static str) {
        match self {
            Self::Task(t) => (t.spec().cli_name, t.as_str(), t.spec().help),
            Self::NmpcExpert => (
                "nmpc-expert",
                "nmpc_expert",
                "The NMPC expert (odometry and routes)",
            ),
            Self::Field => ("field", "field", "The whole field (the field node)"),
            Self::Twin => (
                "twin",
                "twin",
                "The twin (commands in, odometry and IMU out)",
            ),
            Self::Record => (
                "record",
                "record",
                "The recorder (its bag again from its inputs)",
            ),
        }
    }

    /// Its value on a command line spelled `spelling`, the other spelling a hidden alias.
    pub fn possible_value(self, spelling: Spelling) -> PossibleValue {
        let (cli, node, help) = self.names_and_help();
        let (shown, alias) = match spelling {
            Spelling::Cli => (cli, node),
            Spelling::Node => (node, cli),
        };
        let v = PossibleValue::new(shown).help(help);
        if alias == shown {
            v
        } else {
            v.alias(alias)
        }
    }

    /// A clap value parser taking `choices`, listed in that order and spelled `spelling`.
    pub fn value_parser(
        choices: Vec<NodeChoice>,
        spelling: Spelling,
    ) -> impl TypedValueParser<Value = NodeChoice> {
        let values: Vec<PossibleValue> =
            choices.iter().map(|c| c.possible_value(spelling)).collect();
        PossibleValuesParser::new(values.clone()).map(move |s| {
            values
                .iter()
                .zip(&choices)
                .find(|(v, _)| v.matches(&s, false))
                .map(|(_, c)| *c)
                .expect("the possible values are the choices'")
        })
    }

    /// Every task's node, then `rest`.
    pub fn tasks_and(rest: &[NodeChoice]) -> Vec<NodeChoice> {
        Task::ALL
            .iter()
            .map(|t| NodeChoice::Task(*t))
            .chain(rest.iter().copied())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Arg, Command};

    fn parse(choices: Vec<NodeChoice>, spelling: Spelling, s: &str) -> Option<NodeChoice> {
        Command::new("t")
            .arg(
                Arg::new("node")
                    .long("node")
                    .value_parser(NodeChoice::value_parser(choices, spelling)),
            )
            .try_get_matches_from(["t", "--node", s])
            .ok()?
            .get_one::<NodeChoice>("node")
            .copied()
    }

    #[test]
    fn both_spellings_of_each_node_parse_and_others_do_not() {
        let all = || NodeChoice::tasks_and(&[NodeChoice::NmpcExpert, NodeChoice::Field]);
        for spelling in [Spelling::Cli, Spelling::Node] {
            for (s, want) in [
                ("under-canopy", NodeChoice::Task(Task::UNDER_CANOPY)),
                ("under_canopy", NodeChoice::Task(Task::UNDER_CANOPY)),
                ("row_change", NodeChoice::Task(Task::ROW_CHANGE)),
                ("row-change", NodeChoice::Task(Task::ROW_CHANGE)),
                ("waypoint", NodeChoice::Task(Task::WAYPOINT)),
                ("nmpc_expert", NodeChoice::NmpcExpert),
                ("nmpc-expert", NodeChoice::NmpcExpert),
                ("field", NodeChoice::Field),
            ] {
                assert_eq!(parse(all(), spelling, s), Some(want), "{s}");
            }
            assert_eq!(parse(all(), spelling, "record"), None);
        }
        assert_eq!(
            parse(vec![NodeChoice::Field], Spelling::Cli, "waypoint"),
            None
        );
    }
}
