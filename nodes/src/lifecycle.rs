//! The ROS 2 managed-node state machine (the "Managed nodes" design article; rcl_lifecycle's
//! default state machine, whose ids, labels and transitions these are), with no DDS: what a
//! node's `~/change_state` request does, which events it emits and what the node's callbacks
//! decide. [`crate::lifecycle_server`] serves it over the `lifecycle_msgs` services.
//!
//! ```text
//!                 configure            activate
//!  unconfigured ─────────────► inactive ─────────► active
//!       ▲  ◄──────────────────    │  ◄─────────────  │
//!       │        cleanup          │    deactivate    │
//!       └── errorprocessing       └──── shutdown ────┴──► finalized
//! ```
//!
//! A request names a transition from the current primary state (by id, or by label when the
//! label is not empty, as rclcpp accepts); the machine moves to its transition state, runs the
//! node's callback, and follows `transition_success`, `transition_failure` or
//! `transition_error` from there. An error runs `on_error`, which leads back to unconfigured
//! when it succeeds and to finalized when it does not. Each step is one
//! `lifecycle_msgs/TransitionEvent`.
use phantom_msgs::{State, Transition, TransitionDescription, TransitionEvent};

/// The four primary states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primary {
    /// Constructed; no resources for its job.
    Unconfigured,
    /// Configured; publishes no commands.
    Inactive,
    /// Doing its job.
    Active,
    /// Shut down; waits to be destroyed (SIGINT/SIGTERM).
    Finalized,
}

/// What the node's callback is asked to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Callback {
    /// `on_configure`: make what the job needs.
    Configure,
    /// `on_activate`: start doing it.
    Activate,
    /// `on_deactivate`: stop (a zero command for a node that drives).
    Deactivate,
    /// `on_cleanup`: release what configure made.
    Cleanup,
    /// `on_shutdown`, from the primary state given.
    Shutdown(Primary),
    /// `on_error`: a callback failed with an error; recover to unconfigured if possible.
    Error,
}

/// A callback's outcome (rclcpp's `CallbackReturn`), with the reason when it is not success.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Done: follow `transition_success`.
    Success,
    /// Refused, nothing changed: back to the state the transition started from.
    Failure(String),
    /// Something broke on the way: `errorprocessing`.
    Error(String),
}

/// A node's lifecycle callbacks.
pub trait Managed {
    /// Runs `callback`.
    fn on_transition(&mut self, callback: Callback) -> Outcome;
}

impl<F: FnMut(Callback) -> Outcome> Managed for F {
    fn on_transition(&mut self, callback: Callback) -> Outcome {
        self(callback)
    }
}

/// A transition request the machine did not take, and why (the service answers
/// `success: false`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// No transition of that id or label leaves the current state.
    #[error("no transition {requested} from state {state}")]
    NotAvailable {
        /// The request, as id and label.
        requested: String,
        /// The current state's label.
        state: &'static str,
    },
}

/// What a change request did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    /// Whether the node reached the requested transition's goal.
    pub success: bool,
    /// The events, in order (two or four: the request, the callback's result, and
    /// `on_error`'s when there was one).
    pub events: Vec<TransitionEvent>,
    /// The callbacks' reasons when they did not succeed.
    pub reasons: Vec<String>,
}

const UNKNOWN: u8 = State::PRIMARY_STATE_UNKNOWN;
const UNCONFIGURED: u8 = State::PRIMARY_STATE_UNCONFIGURED;
const INACTIVE: u8 = State::PRIMARY_STATE_INACTIVE;
const ACTIVE: u8 = State::PRIMARY_STATE_ACTIVE;
const FINALIZED: u8 = State::PRIMARY_STATE_FINALIZED;
const CONFIGURING: u8 = State::TRANSITION_STATE_CONFIGURING;
const CLEANINGUP: u8 = State::TRANSITION_STATE_CLEANINGUP;
const SHUTTINGDOWN: u8 = State::TRANSITION_STATE_SHUTTINGDOWN;
const ACTIVATING: u8 = State::TRANSITION_STATE_ACTIVATING;
const DEACTIVATING: u8 = State::TRANSITION_STATE_DEACTIVATING;
const ERRORPROCESSING: u8 = State::TRANSITION_STATE_ERRORPROCESSING;

/// Every state, in rcl_lifecycle's order (primary states, then transition states).
const STATES: [(u8, &str); 11] = [
    (UNKNOWN, "unknown"),
    (UNCONFIGURED, "unconfigured"),
    (INACTIVE, "inactive"),
    (ACTIVE, "active"),
    (FINALIZED, "finalized"),
    (CONFIGURING, "configuring"),
    (CLEANINGUP, "cleaningup"),
    (SHUTTINGDOWN, "shuttingdown"),
    (ACTIVATING, "activating"),
    (DEACTIVATING, "deactivating"),
    (ERRORPROCESSING, "errorprocessing"),
];

const SUCCESS: &str = "transition_success";
const FAILURE: &str = "transition_failure";
const ERROR: &str = "transition_error";

/// Every transition: (id, label, start, goal), in rcl_lifecycle's order.
const TRANSITIONS: [(u8, &str, u8, u8); 25] = [
    (
        Transition::TRANSITION_CONFIGURE,
        "configure",
        UNCONFIGURED,
        CONFIGURING,
    ),
    (
        Transition::TRANSITION_ON_CONFIGURE_SUCCESS,
        SUCCESS,
        CONFIGURING,
        INACTIVE,
    ),
    (
        Transition::TRANSITION_ON_CONFIGURE_FAILURE,
        FAILURE,
        CONFIGURING,
        UNCONFIGURED,
    ),
    (
        Transition::TRANSITION_ON_CONFIGURE_ERROR,
        ERROR,
        CONFIGURING,
        ERRORPROCESSING,
    ),
    (
        Transition::TRANSITION_CLEANUP,
        "cleanup",
        INACTIVE,
        CLEANINGUP,
    ),
    (
        Transition::TRANSITION_ON_CLEANUP_SUCCESS,
        SUCCESS,
        CLEANINGUP,
        UNCONFIGURED,
    ),
    (
        Transition::TRANSITION_ON_CLEANUP_FAILURE,
        FAILURE,
        CLEANINGUP,
        INACTIVE,
    ),
    (
        Transition::TRANSITION_ON_CLEANUP_ERROR,
        ERROR,
        CLEANINGUP,
        ERRORPROCESSING,
    ),
    (
        Transition::TRANSITION_ACTIVATE,
        "activate",
        INACTIVE,
        ACTIVATING,
    ),
    (
        Transition::TRANSITION_ON_ACTIVATE_SUCCESS,
        SUCCESS,
        ACTIVATING,
        ACTIVE,
    ),
    (
        Transition::TRANSITION_ON_ACTIVATE_FAILURE,
        FAILURE,
        ACTIVATING,
        INACTIVE,
    ),
    (
        Transition::TRANSITION_ON_ACTIVATE_ERROR,
        ERROR,
        ACTIVATING,
        ERRORPROCESSING,
    ),
    (
        Transition::TRANSITION_DEACTIVATE,
        "deactivate",
        ACTIVE,
        DEACTIVATING,
    ),
    (
        Transition::TRANSITION_ON_DEACTIVATE_SUCCESS,
        SUCCESS,
        DEACTIVATING,
        INACTIVE,
    ),
    (
        Transition::TRANSITION_ON_DEACTIVATE_FAILURE,
        FAILURE,
        DEACTIVATING,
        ACTIVE,
    ),
    (
        Transition::TRANSITION_ON_DEACTIVATE_ERROR,
        ERROR,
        DEACTIVATING,
        ERRORPROCESSING,
    ),
    (
        Transition::TRANSITION_UNCONFIGURED_SHUTDOWN,
        "shutdown",
        UNCONFIGURED,
        SHUTTINGDOWN,
    ),
    (
        Transition::TRANSITION_INACTIVE_SHUTDOWN,
        "shutdown",
        INACTIVE,
        SHUTTINGDOWN,
    ),
    (
        Transition::TRANSITION_ACTIVE_SHUTDOWN,
        "shutdown",
        ACTIVE,
        SHUTTINGDOWN,
    ),
    (
        Transition::TRANSITION_ON_SHUTDOWN_SUCCESS,
        SUCCESS,
        SHUTTINGDOWN,
        FINALIZED,
    ),
    // rcl finalizes a node whose shutdown failed too: there is nothing else to go back to.
    (
        Transition::TRANSITION_ON_SHUTDOWN_FAILURE,
        FAILURE,
        SHUTTINGDOWN,
        FINALIZED,
    ),
    (
        Transition::TRANSITION_ON_SHUTDOWN_ERROR,
        ERROR,
        SHUTTINGDOWN,
        ERRORPROCESSING,
    ),
    (
        Transition::TRANSITION_ON_ERROR_SUCCESS,
        SUCCESS,
        ERRORPROCESSING,
        UNCONFIGURED,
    ),
    (
        Transition::TRANSITION_ON_ERROR_FAILURE,
        FAILURE,
        ERRORPROCESSING,
        FINALIZED,
    ),
    (
        Transition::TRANSITION_ON_ERROR_ERROR,
        ERROR,
        ERRORPROCESSING,
        FINALIZED,
    ),
];

fn label(id: u8) -> &'static str {
    STATES
        .iter()
        .find(|(s, _)| *s == id)
        .map_or("unknown", |(_, l)| l)
}

fn state(id: u8) -> State {
    State {
        id,
        label: label(id).to_owned(),
    }
}

fn describe(t: &(u8, &str, u8, u8)) -> TransitionDescription {
    TransitionDescription {
        transition: Transition {
            id: t.0,
            label: t.1.to_owned(),
        },
        start_state: state(t.2),
        goal_state: state(t.3),
    }
}

/// A node's lifecycle: its current primary state.
#[derive(Debug, Clone)]
pub struct Lifecycle {
    current: u8,
}

impl Default for Lifecycle {
    fn default() -> Self {
        Self {
            current: UNCONFIGURED,
        }
    }
}

impl Lifecycle {
    /// The current state.
    pub fn state(&self) -> State {
        state(self.current)
    }

    /// The current primary state.
    pub fn primary(&self) -> Primary {
        match self.current {
            INACTIVE => Primary::Inactive,
            ACTIVE => Primary::Active,
            FINALIZED => Primary::Finalized,
            _ => Primary::Unconfigured,
        }
    }

    /// Whether the node may do its job (publish commands, record, simulate).
    pub fn is_active(&self) -> bool {
        self.current == ACTIVE
    }

    /// Every state of the machine (`~/get_available_states`).
    pub fn states() -> Vec<State> {
        STATES.iter().map(|(id, _)| state(*id)).collect()
    }

    /// Every transition (`~/get_transition_graph`).
    pub fn graph() -> Vec<TransitionDescription> {
        TRANSITIONS.iter().map(describe).collect()
    }

    /// The transitions a request may take now (`~/get_available_transitions`).
    pub fn available(&self) -> Vec<TransitionDescription> {
        TRANSITIONS
            .iter()
            .filter(|t| t.2 == self.current)
            .map(describe)
            .collect()
    }

    /// Takes the transition `request` names, running `node`'s callback; `now_ns` stamps the
    /// events.
    pub fn change(
        &mut self,
        request: &Transition,
        node: &mut dyn Managed,
        now_ns: u64,
    ) -> Result<Change, Refused> {
        let start = self.current;
        let found = TRANSITIONS.iter().find(|t| {
            t.2 == start
                && !matches!(t.1, SUCCESS | FAILURE | ERROR)
                && if request.label.is_empty() {
                    t.0 == request.id
                } else {
                    t.1 == request.label
                }
        });
        let Some(&(id, name, _, middle)) = found else {
            return Err(Refused::NotAvailable {
                requested: format!("{} {:?}", request.id, request.label),
                state: label(start),
            });
        };
        let mut change = Change {
            success: false,
            events: Vec::new(),
            reasons: Vec::new(),
        };
        self.step(id, name, middle, now_ns, &mut change.events);
        let callback = match middle {
            CONFIGURING => Callback::Configure,
            ACTIVATING => Callback::Activate,
            DEACTIVATING => Callback::Deactivate,
            CLEANINGUP => Callback::Cleanup,
            _ => Callback::Shutdown(self.primary_of(start)),
        };
        let outcome = node.on_transition(callback);
        change.success = outcome == Outcome::Success;
        self.settle(outcome, node, now_ns, &mut change);
        Ok(change)
    }

    fn primary_of(&self, id: u8) -> Primary {
        Self { current: id }.primary()
    }

    /// Follows the result transition of `outcome` from the current transition state (and
    /// `on_error`'s, after an error).
    fn settle(
        &mut self,
        outcome: Outcome,
        node: &mut dyn Managed,
        now_ns: u64,
        change: &mut Change,
    ) {
        let result = match &outcome {
            Outcome::Success => SUCCESS,
            Outcome::Failure(why) | Outcome::Error(why) => {
                change.reasons.push(why.clone());
                if matches!(outcome, Outcome::Failure(_)) {
                    FAILURE
                } else {
                    ERROR
                }
            }
        };
        let from = self.current;
        if let Some(&(id, name, _, goal)) =
            TRANSITIONS.iter().find(|t| t.2 == from && t.1 == result)
        {
            self.step(id, name, goal, now_ns, &mut change.events);
        }
        if self.current == ERRORPROCESSING {
            let recovered = node.on_transition(Callback::Error);
            self.settle(recovered, node, now_ns, change);
        }
    }

    fn step(
        &mut self,
        id: u8,
        name: &str,
        goal: u8,
        now_ns: u64,
        events: &mut Vec<TransitionEvent>,
    ) {
        events.push(TransitionEvent {
            timestamp: now_ns,
            transition: Transition {
                id,
                label: name.to_owned(),
            },
            start_state: state(self.current),
            goal_state: state(goal),
        });
        self.current = goal;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn by_id(id: u8) -> Transition {
        Transition {
            id,
            label: String::new(),
        }
    }

    #[test]
    fn configure_activate_deactivate_cleanup_shutdown_as_rcl_does() {
        let mut lc = Lifecycle::default();
        let mut seen = Vec::new();
        let mut node = |c: Callback| {
            seen.push(c);
            Outcome::Success
        };
        assert_eq!(lc.primary(), Primary::Unconfigured);
        let c = lc
            .change(&by_id(Transition::TRANSITION_CONFIGURE), &mut node, 7)
            .expect("configure");
        assert!(c.success);
        let steps: Vec<(u8, u8, u8)> = c
            .events
            .iter()
            .map(|e| (e.transition.id, e.start_state.id, e.goal_state.id))
            .collect();
        assert_eq!(
            steps,
            [(1, UNCONFIGURED, CONFIGURING), (10, CONFIGURING, INACTIVE)]
        );
        assert_eq!(c.events[1].transition.label, "transition_success");
        assert_eq!(c.events[0].timestamp, 7);
        for (label, goal) in [
            ("activate", Primary::Active),
            ("deactivate", Primary::Inactive),
            ("cleanup", Primary::Unconfigured),
            ("shutdown", Primary::Finalized),
        ] {
            let t = Transition {
                id: 0,
                label: label.to_owned(),
            };
            assert!(lc.change(&t, &mut node, 0).expect(label).success);
            assert_eq!(lc.primary(), goal, "after {label}");
        }
        assert_eq!(
            seen,
            [
                Callback::Configure,
                Callback::Activate,
                Callback::Deactivate,
                Callback::Cleanup,
                Callback::Shutdown(Primary::Unconfigured)
            ]
        );
        assert!(lc.available().is_empty(), "nothing leaves finalized");
    }

    #[test]
    fn a_transition_not_leaving_the_current_state_is_refused_and_changes_nothing() {
        let mut lc = Lifecycle::default();
        let mut calls = 0;
        let mut node = |_| {
            calls += 1;
            Outcome::Success
        };
        let err = lc
            .change(&by_id(Transition::TRANSITION_ACTIVATE), &mut node, 0)
            .expect_err("activate from unconfigured");
        assert!(err.to_string().contains("unconfigured"), "{err}");
        // The callbacks' result transitions cannot be requested.
        assert!(lc
            .change(
                &by_id(Transition::TRANSITION_ON_CONFIGURE_SUCCESS),
                &mut node,
                0
            )
            .is_err());
        assert_eq!((lc.primary(), calls), (Primary::Unconfigured, 0));
    }

    #[test]
    fn a_failed_callback_returns_to_the_start_and_an_error_recovers_through_on_error() {
        let mut lc = Lifecycle::default();
        let mut fail = |_| Outcome::Failure("no model".into());
        let c = lc
            .change(&by_id(Transition::TRANSITION_CONFIGURE), &mut fail, 0)
            .expect("taken");
        assert!(!c.success);
        assert_eq!(c.reasons, ["no model"]);
        assert_eq!(lc.primary(), Primary::Unconfigured);

        let mut broken = |c| match c {
            Callback::Error => Outcome::Success,
            _ => Outcome::Error("disk full".into()),
        };
        let c = lc
            .change(&by_id(Transition::TRANSITION_CONFIGURE), &mut broken, 0)
            .expect("taken");
        let ids: Vec<u8> = c.events.iter().map(|e| e.transition.id).collect();
        assert_eq!(ids, [1, 12, 60], "configure, error, on_error success");
        assert_eq!(lc.primary(), Primary::Unconfigured);

        let mut hopeless = |_| Outcome::Error("gone".into());
        lc.change(&by_id(Transition::TRANSITION_CONFIGURE), &mut hopeless, 0)
            .expect("taken");
        assert_eq!(lc.primary(), Primary::Finalized, "on_error failed too");
    }

    #[test]
    fn the_graph_has_every_transition_and_the_states_every_state() {
        assert_eq!(Lifecycle::graph().len(), 25);
        assert_eq!(Lifecycle::states().len(), 11);
        let from_active: Vec<String> = Lifecycle { current: ACTIVE }
            .available()
            .iter()
            .map(|t| t.transition.label.clone())
            .collect();
        assert_eq!(from_active, ["deactivate", "shutdown"]);
    }
}
