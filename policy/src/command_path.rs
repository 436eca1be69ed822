//! The robot's command path: observation (grid, route waypoint, last command) → policy →
//! safety filter → the command sent, with the command sent fed back as the next observation's
//! last action. One type for the nodes, replay, the demo, training and evaluation, so a model
//! is trained and judged on the code the robot runs.
//!
//! Where the policy runs here ([`CommandPath::tick`]: the nodes, replay, the demo and
//! evaluation) and where a trainer runs it batched over many environments, the path is split
//! in the same two halves: [`CommandPath::observation`] (the last command written in) and
//! [`CommandPath::command`] (the proposal through the safety filter).
use phantom_core::safety::{SafetyFilter, SafetySettings, SafetyStatus, VelocityCommand};
use phantom_core::SettingsError;

use crate::contract::{GridGeometry, Task};
use crate::error::PolicyError;
use crate::observation::ObservationBuilder;
use crate::policy::{Policy, PolicyOutput};

/// What one tick of [`CommandPath::tick`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandTick {
    /// The command to send (already through the safety filter).
    pub cmd: VelocityCommand,
    /// Why the safety filter changed it, if it did.
    pub status: SafetyStatus,
    /// The policy's output before safety, when it ran and succeeded.
    pub policy: Option<PolicyOutput>,
}

/// Observation builder, safety filter and the last command sent.
#[derive(Debug)]
pub struct CommandPath {
    observation: ObservationBuilder,
    safety: SafetyFilter,
    last: VelocityCommand,
}

impl CommandPath {
    /// The path of `task` with a grid of `grid` (ignored by the waypoint task), a decoder
    /// conditioned on the last command or not, and the safety filter's settings.
    pub fn new(
        task: Task,
        grid: &GridGeometry,
        conditioned: bool,
        safety: SafetySettings,
    ) -> Result<Self, SettingsError> {
        Ok(Self {
            observation: ObservationBuilder::new(task, grid, conditioned),
            safety: SafetyFilter::new(safety)?,
            last: VelocityCommand::ZERO,
        })
    }

    /// The observation's parts.
    pub fn observation_builder(&self) -> &ObservationBuilder {
        &self.observation
    }

    /// The observation's parts, to write the grid and the waypoint into.
    pub fn observation_mut(&mut self) -> &mut ObservationBuilder {
        &mut self.observation
    }

    /// The observation for this tick: the parts as written, and the last command sent.
    pub fn observation(&mut self) -> &[f32] {
        self.observation.set_last_action(self.last_action());
        self.observation.values()
    }

    /// The last command sent, as the policy sees it.
    pub fn last_action(&self) -> [f32; 2] {
        [self.last.v_m_s as f32, self.last.omega_rad_s as f32]
    }

    /// The policy's proposal (`None`: it did not run or failed, which proposes zero) through
    /// the safety filter at `now_ns`; the result is the command sent and the next last action.
    pub fn command(
        &mut self,
        proposed: Option<VelocityCommand>,
        now_ns: u64,
    ) -> (VelocityCommand, SafetyStatus) {
        let (cmd, status) = self
            .safety
            .filter(proposed.unwrap_or(VelocityCommand::ZERO), now_ns);
        self.last = cmd;
        (cmd, status)
    }

    /// One tick: when `ready`, the policy on [`observation`](Self::observation), then
    /// [`command`](Self::command). A policy failure proposes zero and is returned.
    pub fn tick(
        &mut self,
        policy: &mut Policy,
        ready: bool,
        now_ns: u64,
    ) -> (CommandTick, Option<PolicyError>) {
        let mut error = None;
        let mut output = None;
        if ready {
            let last = self.last_action();
            match policy.step(self.observation(), last) {
                Ok(out) => output = Some(out),
                Err(e) => error = Some(e),
            }
        }
        let proposed =
            output.map(|o| VelocityCommand::new(f64::from(o.v_m_s), f64::from(o.omega_rad_s)));
        let (cmd, status) = self.command(proposed, now_ns);
        (
            CommandTick {
                cmd,
                status,
                policy: output,
            },
            error,
        )
    }

    /// The safety filter (input ages, settings).
    pub fn safety(&self) -> &SafetyFilter {
        &self.safety
    }

    /// The safety filter, to note inputs and change settings.
    pub fn safety_mut(&mut self) -> &mut SafetyFilter {
        &mut self.safety
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.last = self.safety.stop();
        self.last
    }

    /// A new episode (training, evaluation): a fresh safety filter with the same settings,
    /// the last command zero.
    pub fn reset(&mut self) {
        let settings = self.safety.settings().clone();
        self.safety = SafetyFilter::new(settings).expect("settings the filter already runs with");
        self.last = VelocityCommand::ZERO;
    }
}
