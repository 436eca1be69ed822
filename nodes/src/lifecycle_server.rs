//! A node's lifecycle over DDS: the `lifecycle_msgs` services rclcpp's managed nodes offer
//! (`~/change_state`, `~/get_state`, `~/get_available_states`, `~/get_available_transitions`,
//! and the `~/transition_event` topic, so `ros2 lifecycle`, rclpy's service clients and Nav2's
//! lifecycle manager drive a Phantom node as they drive any other.
//!
//! Not served yet: `~/get_transition_graph`. Its answer (25 transitions, 1.5 KB) is the one
//! reply larger than a datagram, and RustDDS 0.15.1 writes a fragmented sample that carries
//! inline QoS (every service reply carries its request's sample identity) one byte off: a
//! debug build's assertion kills the participant's event loop, and with the assertion off the
//! reply never reaches rclpy. [`Lifecycle::graph`] has the graph for when it can be sent.
//!
//! The node's own loop calls [`LifecycleServer::serve`] once per iteration (it wakes at least
//! every 50 ms), so a transition's callback runs on the loop's thread, between two cycles, and
//! never races a command. With `autostart` (the default), [`LifecycleServer::autostart`]
//! configures and activates the node at start, as a lifecycle manager would.
use anyhow::{anyhow, bail, Result};
use phantom_msgs::types::lifecycle_msgs::{
    ChangeStateRequest, ChangeStateResponse, Empty, GetAvailableStatesResponse,
    GetAvailableTransitionsResponse, GetStateResponse,
};
use phantom_msgs::{Transition, TransitionEvent};
use ros2_client::ros2::LogLevel;
use ros2_client::service::{Server, ServiceMapping};
use ros2_client::{Name, Publisher, ServiceTypeName};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::dds::{reliable_qos, RosNode};
use crate::lifecycle::{Lifecycle, Managed, Primary};

/// A `phantom_msgs` service half as ros2-client carries it (its `Message` is a foreign trait).
///
/// Written with zero bytes after the message up to a whole number of 4-byte words: RustDDS
/// 0.15.1 sizes a sample that carries inline QoS (a service reply carries its request's sample
/// identity) as if its payload were padded, writes it unpadded, and its debug build's
/// assertion then kills the participant's event loop (a 1409-byte transition graph did).
/// A reader decodes the fields and ignores the tail, as it ignores rclpy's own padding.
#[derive(Debug, Clone, Deserialize)]
#[serde(transparent)]
pub struct Wire<T>(pub T);

impl<T: Serialize> Serialize for Wire<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple as _;
        let len = phantom_msgs::cdr::encode("service reply", &self.0)
            .map_or(0, |v| v.len().saturating_sub(phantom_msgs::cdr::HEADER_LEN));
        let pad = (4 - len % 4) % 4;
        let mut t = s.serialize_tuple(1 + pad)?;
        t.serialize_element(&self.0)?;
        for _ in 0..pad {
            t.serialize_element(&0u8)?;
        }
        t.end()
    }
}

impl<T: Serialize + DeserializeOwned> ros2_client::Message for Wire<T> {}

type Service<Req, Resp> = Server<Wire<Req>, Wire<Resp>>;

/// The lifecycle services and event topic of one node, and its state.
#[allow(missing_debug_implementations)] // ros2_client servers are not Debug
pub struct LifecycleServer {
    machine: Lifecycle,
    change_state: Service<ChangeStateRequest, ChangeStateResponse>,
    get_state: Service<Empty, GetStateResponse>,
    get_available_states: Service<Empty, GetAvailableStatesResponse>,
    get_available_transitions: Service<Empty, GetAvailableTransitionsResponse>,
    events: Publisher<TransitionEvent>,
    /// The last callback's reason for not succeeding (for `/diagnostics`).
    last_refusal: Option<String>,
    /// When the requests are next looked at, ns: a loop that wakes for every IMU sample
    /// would otherwise poll four readers a hundred times a second.
    next_look_ns: u64,
}

/// How often pending requests are looked at: a person or a manager does not notice 50 ms.
const LOOK_PERIOD_NS: u64 = 50_000_000;

fn server<Req, Resp>(
    ros: &mut RosNode,
    name: &str,
    service_type: &str,
) -> Result<Service<Req, Resp>>
where
    Req: Serialize + DeserializeOwned + Clone + 'static,
    Resp: Serialize + DeserializeOwned + 'static,
{
    let node = ros.node.fully_qualified_name();
    let full = Name::new(&node, name).map_err(|e| anyhow!("service {node}/{name}: {e:?}"))?;
    // rmw_qos_profile_services_default: reliable, volatile, keep last 10.
    let qos = reliable_qos(10);
    ros.node
        .create_server::<Wire<Req>, Wire<Resp>>(
            ServiceMapping::Enhanced,
            &full,
            &ServiceTypeName::new("lifecycle_msgs", service_type),
            qos.clone(),
            qos,
        )
        .map_err(|e| anyhow!("service {node}/{name}: {e:?}"))
}

/// Answers every pending request of `service` with `answer`.
fn answer_all<Req, Resp>(
    service: &Service<Req, Resp>,
    name: &str,
    ros: &RosNode,
    mut answer: impl FnMut(Req) -> Resp,
) where
    Req: Serialize + DeserializeOwned + Clone + 'static,
    Resp: Serialize + DeserializeOwned + 'static,
{
    loop {
        match service.receive_request() {
            Ok(Some((id, Wire(request)))) => {
                if let Err(e) = service.send_response(id, Wire(answer(request))) {
                    ros.log(LogLevel::Warn, &format!("{name}: answer not sent: {e:?}"));
                }
            }
            Ok(None) => return,
            Err(e) => {
                ros.log(LogLevel::Warn, &format!("{name}: bad request: {e:?}"));
                return;
            }
        }
    }
}

impl LifecycleServer {
    /// The services and the event topic of `ros`'s node, unconfigured.
    pub fn new(ros: &mut RosNode, args: &crate::ros_args::RosArgs) -> Result<Self> {
        let node = ros.node.fully_qualified_name();
        let event_topic = args.remap(&format!("{}/transition_event", node.trim_end_matches('/')));
        Ok(Self {
            machine: Lifecycle::default(),
            change_state: server(ros, "change_state", "ChangeState")?,
            get_state: server(ros, "get_state", "GetState")?,
            get_available_states: server(ros, "get_available_states", "GetAvailableStates")?,
            get_available_transitions: server(
                ros,
                "get_available_transitions",
                "GetAvailableTransitions",
            )?,
            events: ros.publisher::<TransitionEvent>(&event_topic, &reliable_qos(10))?,
            last_refusal: None,
            next_look_ns: 0,
        })
    }

    /// The current primary state.
    pub fn primary(&self) -> Primary {
        self.machine.primary()
    }

    /// Whether the node may do its job.
    pub fn is_active(&self) -> bool {
        self.machine.is_active()
    }

    /// The current state's label (`active`, `inactive`, ...).
    pub fn state_label(&self) -> String {
        self.machine.state().label
    }

    /// Why the last transition did not succeed, while the node is not active.
    pub fn refusal(&self) -> Option<&str> {
        self.last_refusal.as_deref()
    }

    /// The node's state as `/diagnostics` says it when it is not active: (message, level is
    /// an error).
    pub fn inactive_status(&self) -> (String, bool) {
        let state = self.machine.state().label;
        match &self.last_refusal {
            Some(why) => (format!("{state}: {why}"), true),
            None => (format!("{state}: publishing no commands"), false),
        }
    }

    /// `/diagnostics` of a node that is not active, once a second: its state, and why when
    /// a transition failed (an error: it cannot do its job).
    pub fn report_inactive(
        &self,
        diagnostics: &mut crate::diagnostics::Diagnostics,
        now_ns: u64,
        mut values: Vec<(String, String)>,
    ) {
        if diagnostics.due(now_ns) {
            let (message, error) = self.inactive_status();
            let level = if error {
                crate::diagnostics::Level::Error
            } else {
                crate::diagnostics::Level::Warn
            };
            values.push(("lifecycle".to_owned(), self.state_label()));
            diagnostics.publish(now_ns, level, message, values);
        }
    }

    /// Configures and activates `node` (autostart); an error names the callback's reason, so
    /// `ros2 run` with a model that cannot load fails at once, as before the lifecycle.
    pub fn autostart(&mut self, ros: &RosNode, node: &mut dyn Managed) -> Result<()> {
        for id in [
            Transition::TRANSITION_CONFIGURE,
            Transition::TRANSITION_ACTIVATE,
        ] {
            let request = Transition {
                id,
                label: String::new(),
            };
            if !self.take(ros, &request, node) {
                bail!(
                    "autostart: {} failed: {}",
                    if id == Transition::TRANSITION_CONFIGURE {
                        "configure"
                    } else {
                        "activate"
                    },
                    self.last_refusal.as_deref().unwrap_or("refused")
                );
            }
        }
        Ok(())
    }

    /// Takes `request`, publishing its events and logging what happened; whether it reached
    /// the transition's goal.
    fn take(&mut self, ros: &RosNode, request: &Transition, node: &mut dyn Managed) -> bool {
        let name = ros.node.fully_qualified_name();
        match self.machine.change(request, node, ros.now_ns()) {
            Ok(change) => {
                for e in &change.events {
                    if let Err(err) = self.events.publish(e.clone()) {
                        ros.log(LogLevel::Warn, &format!("transition_event: {err:?}"));
                    }
                }
                let path: Vec<&str> = change
                    .events
                    .iter()
                    .map(|e| e.goal_state.label.as_str())
                    .collect();
                if change.success {
                    self.last_refusal = None;
                    ros.log(LogLevel::Info, &format!("{name}: {}", path.join(" → ")));
                } else {
                    let why = change.reasons.join("; ");
                    ros.log(
                        LogLevel::Error,
                        &format!(
                            "{name}: {} failed ({why}): {}",
                            request_text(request),
                            path.join(" → ")
                        ),
                    );
                    self.last_refusal = Some(why);
                }
                change.success
            }
            Err(refused) => {
                ros.log(LogLevel::Warn, &format!("{name}: {refused}"));
                false
            }
        }
    }

    /// Answers the pending lifecycle requests, running `node`'s callbacks for changes.
    pub fn serve(&mut self, ros: &RosNode, node: &mut dyn Managed) {
        let now_ns = ros.now_ns();
        if now_ns < self.next_look_ns {
            return;
        }
        self.next_look_ns = now_ns + LOOK_PERIOD_NS;
        let mut requests = Vec::new();
        answer_all(&self.get_state, "get_state", ros, |_| GetStateResponse {
            current_state: self.machine.state(),
        });
        answer_all(
            &self.get_available_states,
            "get_available_states",
            ros,
            |_| GetAvailableStatesResponse {
                available_states: Lifecycle::states(),
            },
        );
        answer_all(
            &self.get_available_transitions,
            "get_available_transitions",
            ros,
            |_| GetAvailableTransitionsResponse {
                available_transitions: self.machine.available(),
            },
        );
        loop {
            match self.change_state.receive_request() {
                Ok(Some((id, Wire(request)))) => requests.push((id, request)),
                Ok(None) => break,
                Err(e) => {
                    ros.log(LogLevel::Warn, &format!("change_state: bad request: {e:?}"));
                    break;
                }
            }
        }
        for (id, request) in requests {
            let success = self.take(ros, &request.transition, node);
            if let Err(e) = self
                .change_state
                .send_response(id, Wire(ChangeStateResponse { success }))
            {
                ros.log(
                    LogLevel::Warn,
                    &format!("change_state: answer not sent: {e:?}"),
                );
            }
        }
    }
}

fn request_text(t: &Transition) -> String {
    if t.label.is_empty() {
        format!("transition {}", t.id)
    } else {
        t.label.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reply_is_written_in_whole_words_and_reads_back() {
        for n in 0..4 {
            let reply = GetStateResponse {
                current_state: phantom_msgs::State {
                    id: 1,
                    label: "x".repeat(n),
                },
            };
            let bytes = phantom_msgs::cdr::encode("w", &Wire(reply.clone())).expect("encode");
            assert_eq!((bytes.len() - 4) % 4, 0, "{n}: {bytes:?}");
            let plain = phantom_msgs::cdr::encode("p", &reply).expect("encode");
            assert_eq!(&bytes[..plain.len()], &plain[..], "the message, then zeros");
            assert!(bytes[plain.len()..].iter().all(|b| *b == 0));
        }
    }
}
