//! `lifecycle_msgs`: the managed-node (ROS 2 lifecycle) state machine's messages and the
//! request/response types of its services (`~/change_state`, `~/get_state`,
//! `~/get_available_states`, `~/get_available_transitions`, `~/get_transition_graph`).
//!
//! The messages are [`RosMessage`](crate::RosMessage)s like every other type. The service
//! halves are plain structs with the field layout of the `.srv` files in
//! `interfaces/lifecycle_msgs/srv/` (`pkg/srv/Name_Request`, `pkg/srv/Name_Response`); an
//! empty request carries the one `uint8` member rosidl gives every empty structure, so its CDR
//! is the byte rclpy writes (`tests/rclpy_interop.rs` checks both halves of every service).
use serde::{Deserialize, Serialize};

use crate::cdr::{self, CdrError};
use crate::message::ros_message;

/// `lifecycle_msgs/msg/State`: a primary or transition state of the lifecycle.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct State {
    /// One of the constants below.
    pub id: u8,
    /// Its name (`unconfigured`, `inactive`, ...).
    pub label: String,
}

impl State {
    /// `PRIMARY_STATE_UNKNOWN`.
    pub const PRIMARY_STATE_UNKNOWN: u8 = 0;
    /// `PRIMARY_STATE_UNCONFIGURED`.
    pub const PRIMARY_STATE_UNCONFIGURED: u8 = 1;
    /// `PRIMARY_STATE_INACTIVE`.
    pub const PRIMARY_STATE_INACTIVE: u8 = 2;
    /// `PRIMARY_STATE_ACTIVE`.
    pub const PRIMARY_STATE_ACTIVE: u8 = 3;
    /// `PRIMARY_STATE_FINALIZED`.
    pub const PRIMARY_STATE_FINALIZED: u8 = 4;
    /// `TRANSITION_STATE_CONFIGURING`.
    pub const TRANSITION_STATE_CONFIGURING: u8 = 10;
    /// `TRANSITION_STATE_CLEANINGUP`.
    pub const TRANSITION_STATE_CLEANINGUP: u8 = 11;
    /// `TRANSITION_STATE_SHUTTINGDOWN`.
    pub const TRANSITION_STATE_SHUTTINGDOWN: u8 = 12;
    /// `TRANSITION_STATE_ACTIVATING`.
    pub const TRANSITION_STATE_ACTIVATING: u8 = 13;
    /// `TRANSITION_STATE_DEACTIVATING`.
    pub const TRANSITION_STATE_DEACTIVATING: u8 = 14;
    /// `TRANSITION_STATE_ERRORPROCESSING`.
    pub const TRANSITION_STATE_ERRORPROCESSING: u8 = 15;
}

/// `lifecycle_msgs/msg/Transition`: a transition's id and label.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Transition {
    /// One of the constants below.
    pub id: u8,
    /// Its name (`configure`, `transition_success`, ...).
    pub label: String,
}

impl Transition {
    /// `TRANSITION_CREATE`.
    pub const TRANSITION_CREATE: u8 = 0;
    /// `TRANSITION_CONFIGURE`.
    pub const TRANSITION_CONFIGURE: u8 = 1;
    /// `TRANSITION_CLEANUP`.
    pub const TRANSITION_CLEANUP: u8 = 2;
    /// `TRANSITION_ACTIVATE`.
    pub const TRANSITION_ACTIVATE: u8 = 3;
    /// `TRANSITION_DEACTIVATE`.
    pub const TRANSITION_DEACTIVATE: u8 = 4;
    /// `TRANSITION_UNCONFIGURED_SHUTDOWN`.
    pub const TRANSITION_UNCONFIGURED_SHUTDOWN: u8 = 5;
    /// `TRANSITION_INACTIVE_SHUTDOWN`.
    pub const TRANSITION_INACTIVE_SHUTDOWN: u8 = 6;
    /// `TRANSITION_ACTIVE_SHUTDOWN`.
    pub const TRANSITION_ACTIVE_SHUTDOWN: u8 = 7;
    /// `TRANSITION_DESTROY`.
    pub const TRANSITION_DESTROY: u8 = 8;
    /// `TRANSITION_ON_CONFIGURE_SUCCESS`.
    pub const TRANSITION_ON_CONFIGURE_SUCCESS: u8 = 10;
    /// `TRANSITION_ON_CONFIGURE_FAILURE`.
    pub const TRANSITION_ON_CONFIGURE_FAILURE: u8 = 11;
    /// `TRANSITION_ON_CONFIGURE_ERROR`.
    pub const TRANSITION_ON_CONFIGURE_ERROR: u8 = 12;
    /// `TRANSITION_ON_CLEANUP_SUCCESS`.
    pub const TRANSITION_ON_CLEANUP_SUCCESS: u8 = 20;
    /// `TRANSITION_ON_CLEANUP_FAILURE`.
    pub const TRANSITION_ON_CLEANUP_FAILURE: u8 = 21;
    /// `TRANSITION_ON_CLEANUP_ERROR`.
    pub const TRANSITION_ON_CLEANUP_ERROR: u8 = 22;
    /// `TRANSITION_ON_ACTIVATE_SUCCESS`.
    pub const TRANSITION_ON_ACTIVATE_SUCCESS: u8 = 30;
    /// `TRANSITION_ON_ACTIVATE_FAILURE`.
    pub const TRANSITION_ON_ACTIVATE_FAILURE: u8 = 31;
    /// `TRANSITION_ON_ACTIVATE_ERROR`.
    pub const TRANSITION_ON_ACTIVATE_ERROR: u8 = 32;
    /// `TRANSITION_ON_DEACTIVATE_SUCCESS`.
    pub const TRANSITION_ON_DEACTIVATE_SUCCESS: u8 = 40;
    /// `TRANSITION_ON_DEACTIVATE_FAILURE`.
    pub const TRANSITION_ON_DEACTIVATE_FAILURE: u8 = 41;
    /// `TRANSITION_ON_DEACTIVATE_ERROR`.
    pub const TRANSITION_ON_DEACTIVATE_ERROR: u8 = 42;
    /// `TRANSITION_ON_SHUTDOWN_SUCCESS`.
    pub const TRANSITION_ON_SHUTDOWN_SUCCESS: u8 = 50;
    /// `TRANSITION_ON_SHUTDOWN_FAILURE`.
    pub const TRANSITION_ON_SHUTDOWN_FAILURE: u8 = 51;
    /// `TRANSITION_ON_SHUTDOWN_ERROR`.
    pub const TRANSITION_ON_SHUTDOWN_ERROR: u8 = 52;
    /// `TRANSITION_ON_ERROR_SUCCESS`.
    pub const TRANSITION_ON_ERROR_SUCCESS: u8 = 60;
    /// `TRANSITION_ON_ERROR_FAILURE`.
    pub const TRANSITION_ON_ERROR_FAILURE: u8 = 61;
    /// `TRANSITION_ON_ERROR_ERROR`.
    pub const TRANSITION_ON_ERROR_ERROR: u8 = 62;
    /// `TRANSITION_CALLBACK_SUCCESS`.
    pub const TRANSITION_CALLBACK_SUCCESS: u8 = 97;
    /// `TRANSITION_CALLBACK_FAILURE`.
    pub const TRANSITION_CALLBACK_FAILURE: u8 = 98;
    /// `TRANSITION_CALLBACK_ERROR`.
    pub const TRANSITION_CALLBACK_ERROR: u8 = 99;
}

/// `lifecycle_msgs/msg/TransitionDescription`: a transition with the states it joins.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TransitionDescription {
    /// The transition.
    pub transition: Transition,
    /// The state it starts from.
    pub start_state: State,
    /// The state it leads to.
    pub goal_state: State,
}

/// `lifecycle_msgs/msg/TransitionEvent`: published on `~/transition_event` at each step.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TransitionEvent {
    /// When it happened (the node's clock, ns).
    pub timestamp: u64,
    /// The transition taken.
    pub transition: Transition,
    /// The state it left.
    pub start_state: State,
    /// The state it reached.
    pub goal_state: State,
}

ros_message!(State, LIFECYCLE_MSGS__STATE, "lifecycle_msgs/msg/State");
ros_message!(
    Transition,
    LIFECYCLE_MSGS__TRANSITION,
    "lifecycle_msgs/msg/Transition"
);
ros_message!(
    TransitionDescription,
    LIFECYCLE_MSGS__TRANSITIONDESCRIPTION,
    "lifecycle_msgs/msg/TransitionDescription"
);
ros_message!(
    TransitionEvent,
    LIFECYCLE_MSGS__TRANSITIONEVENT,
    "lifecycle_msgs/msg/TransitionEvent"
);

/// One half of a service (`pkg/srv/Name_Request` or `_Response`): its ROS name and CDR.
pub trait ServiceHalf: Serialize + serde::de::DeserializeOwned + Clone + std::fmt::Debug {
    /// `pkg/srv/Name_Request` or `pkg/srv/Name_Response`.
    const TYPE_NAME: &'static str;

    /// A full CDR payload (encapsulation header included).
    fn to_cdr(&self) -> Result<Vec<u8>, CdrError> {
        cdr::encode(Self::TYPE_NAME, self)
    }

    /// Decodes a full CDR payload (encapsulation header included).
    fn from_cdr(payload: &[u8]) -> Result<Self, CdrError> {
        cdr::decode(Self::TYPE_NAME, payload)
    }
}

/// The member rosidl adds to a structure with no fields (`uint8
/// structure_needs_at_least_one_member`), always 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Empty {
    /// Always 0.
    pub structure_needs_at_least_one_member: u8,
}

/// `lifecycle_msgs/srv/ChangeState` request: the transition to take (by id, or by label
/// when the label is not empty, as rclcpp accepts either).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateRequest {
    /// The transition.
    pub transition: Transition,
}

/// `lifecycle_msgs/srv/ChangeState` response.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateResponse {
    /// Whether the node reached the transition's goal.
    pub success: bool,
}

/// `lifecycle_msgs/srv/GetState` request (no fields).
pub type GetStateRequest = Empty;

/// `lifecycle_msgs/srv/GetState` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetStateResponse {
    /// The node's state now.
    pub current_state: State,
}

/// `lifecycle_msgs/srv/GetAvailableStates` request (no fields).
pub type GetAvailableStatesRequest = Empty;

/// `lifecycle_msgs/srv/GetAvailableStates` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableStatesResponse {
    /// Every state of the machine.
    pub available_states: Vec<State>,
}

/// `lifecycle_msgs/srv/GetAvailableTransitions` request (no fields); also the type of
/// `~/get_transition_graph`.
pub type GetAvailableTransitionsRequest = Empty;

/// `lifecycle_msgs/srv/GetAvailableTransitions` response.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableTransitionsResponse {
    /// The transitions (from the current state, or all of them for the graph).
    pub available_transitions: Vec<TransitionDescription>,
}

/// A service half that is written under a type name of its own (the empty requests share one
/// struct).
macro_rules! service_half {
    ($ty:ty, $name:literal) => {
        impl ServiceHalf for $ty {
            const TYPE_NAME: &'static str = $name;
        }
    };
}
service_half!(ChangeStateRequest, "lifecycle_msgs/srv/ChangeState_Request");
service_half!(
    ChangeStateResponse,
    "lifecycle_msgs/srv/ChangeState_Response"
);
service_half!(GetStateResponse, "lifecycle_msgs/srv/GetState_Response");
service_half!(
    GetAvailableStatesResponse,
    "lifecycle_msgs/srv/GetAvailableStates_Response"
);
service_half!(
    GetAvailableTransitionsResponse,
    "lifecycle_msgs/srv/GetAvailableTransitions_Response"
);
// The three empty requests are one struct; its CDR does not depend on the name.
service_half!(Empty, "lifecycle_msgs/srv/GetState_Request");

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::RosMessage;

    #[test]
    fn constants_are_those_of_the_msg_texts() {
        let state = State::definition();
        for (name, value) in [
            (
                "PRIMARY_STATE_UNCONFIGURED",
                State::PRIMARY_STATE_UNCONFIGURED,
            ),
            ("PRIMARY_STATE_FINALIZED", State::PRIMARY_STATE_FINALIZED),
            (
                "TRANSITION_STATE_ERRORPROCESSING",
                State::TRANSITION_STATE_ERRORPROCESSING,
            ),
        ] {
            let line = format!("uint8 {name} = {value}");
            assert!(state.lines().any(|l| l.trim() == line), "no `{line}`");
        }
        let transition = Transition::definition();
        for (name, value) in [
            ("TRANSITION_CONFIGURE", Transition::TRANSITION_CONFIGURE),
            (
                "TRANSITION_ACTIVE_SHUTDOWN",
                Transition::TRANSITION_ACTIVE_SHUTDOWN,
            ),
            (
                "TRANSITION_ON_ERROR_ERROR",
                Transition::TRANSITION_ON_ERROR_ERROR,
            ),
            (
                "TRANSITION_CALLBACK_ERROR",
                Transition::TRANSITION_CALLBACK_ERROR,
            ),
        ] {
            let found = transition.lines().any(|l| {
                l.split_once('=').is_some_and(|(k, v)| {
                    k.trim() == format!("uint8 {name}") && v.trim() == value.to_string()
                })
            });
            assert!(found, "no `{name} = {value}` in Transition.msg");
        }
    }

    #[test]
    fn an_empty_request_is_one_zero_byte() {
        assert_eq!(
            Empty::default().to_cdr().expect("encode"),
            [0x00, 0x01, 0x00, 0x00, 0x00]
        );
    }
}
