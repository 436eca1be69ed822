//! A node's pipeline through its lifecycle ([`crate::lifecycle`]): built on `configure`,
//! rebuilt on an `activate` after it drove (so a robot handed back to the node starts from a
//! stop, with no rate-limiter or route memory of the last run), the zero command on
//! `deactivate` and on `shutdown` from active, dropped on `cleanup`, `shutdown` and `on_error`.
use anyhow::Result;

use crate::dds::RosNode;
use crate::lifecycle::{Callback, Outcome, Primary};
use crate::node_common::CmdVelPublisher;

/// Builds a node's pipeline, taking the parameters an operator changed while it ran.
pub type Make<'m, P, Q> = &'m mut dyn FnMut(Option<&Q>) -> Result<P>;

/// The pipeline of a managed node, if it is configured.
#[allow(missing_debug_implementations)] // holds a closure
pub struct PipelineSlot<'m, P, Q> {
    make: Make<'m, P, Q>,
    /// The pipeline (configured: inactive or active).
    pub pipeline: Option<P>,
    /// Whether it has ticked since it was built.
    pub drove: bool,
    /// The parameters changed while running, for a rebuilt pipeline.
    pub changed: Option<Q>,
}

impl<'m, P, Q> PipelineSlot<'m, P, Q> {
    /// An unconfigured slot.
    pub fn new(make: Make<'m, P, Q>) -> Self {
        Self {
            make,
            pipeline: None,
            drove: false,
            changed: None,
        }
    }

    fn build(&mut self) -> Outcome {
        match (self.make)(self.changed.as_ref()) {
            Ok(p) => {
                self.pipeline = Some(p);
                self.drove = false;
                Outcome::Success
            }
            Err(e) => Outcome::Failure(crate::error_text::anyhow_chain(&e)),
        }
    }

    /// The node's lifecycle callbacks; `cmd` (a node that drives) sends the zero command on
    /// the way out of active.
    pub fn on(
        &mut self,
        callback: Callback,
        cmd: Option<&CmdVelPublisher>,
        ros: &RosNode,
    ) -> Outcome {
        match callback {
            Callback::Configure => self.build(),
            Callback::Activate if self.pipeline.is_none() => {
                Outcome::Error("no pipeline to activate".to_owned())
            }
            Callback::Activate if self.drove => self.build(),
            Callback::Activate => Outcome::Success,
            Callback::Deactivate | Callback::Shutdown(Primary::Active) => {
                if let Some(Err(e)) = cmd.map(|c| c.publish_zero(ros)) {
                    return Outcome::Error(e.to_string());
                }
                if matches!(callback, Callback::Shutdown(_)) {
                    self.pipeline = None;
                }
                Outcome::Success
            }
            Callback::Cleanup | Callback::Shutdown(_) | Callback::Error => {
                self.pipeline = None;
                Outcome::Success
            }
        }
    }
}
