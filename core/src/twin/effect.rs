//! The one trait every twin effect implements.
use super::state::{BodyVelocity, Rate, TwinInput, TwinState};
use crate::settings_error::SettingsError;

/// One effect of the twin. Every hook defaults to "no change", so an effect implements only
/// the stage it acts in (see the module docs for the order of stages).
pub trait TwinEffect {
    /// Command stage, once per step: the target the actuators track, from the command (or the
    /// previous effect's target). `state` is the state at the start of the step.
    fn command(&mut self, target: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        target
    }

    /// Rate stage, at every RK4 evaluation: the velocity derivative at the intermediate state
    /// `state`, given the step's `target` and the rate so far.
    fn rate(&self, rate: Rate, _target: &TwinInput, _state: &TwinState) -> Rate {
        rate
    }

    /// Body stage, at every RK4 evaluation: the body velocity that moves the pose.
    fn body(&self, body: BodyVelocity, _state: &TwinState) -> BodyVelocity {
        body
    }

    /// Post stage, once per step: constrain the integrated state.
    fn post(&self, _state: &mut TwinState) {}

    /// Checks the parameters for integration with step `dt_s`; the error's field is relative
    /// to the effect's sub-map (the caller prefixes the effect's name).
    fn validate(&self, dt_s: f64) -> Result<(), SettingsError>;
}
