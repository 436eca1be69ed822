//! The robot's command path: observation (grid, route waypoint, last command) → policy →
//! safety filter → the command sent, with the command sent fed back as the next observation's
//! last action. One type for the nodes, replay, the demo, training and evaluation, so a model
//! is trained and judged on the code the robot runs.
//!
//! Where the policy runs here ([`CommandPath::tick`]: the nodes, replay, the demo and
//! evaluation) and where a trainer runs it batched over many environments, the path is split
//! in the same two halves: [`CommandPath::observation`] (the last command written in) and
//! [`CommandPath::command`] (the proposal through the safety filter).
//!
//! **Mirrored** ([`CommandPath::set_mirrored`]): the policy sees the world mirrored across the
//! robot's x axis and its command is mirrored back ([`crate::mirror`]), so a policy trained
//! on left row changes drives right ones. Both halves apply it: [`CommandPath::observation`]
//! and [`CommandPath::last_action`] are in the policy's (mirrored) frame, and
//! [`CommandPath::command`] takes the policy's proposal in that frame. The safety filter and
//! the command sent are always in the robot's frame.
use phantom_core::safety::{SafetyFilter, SafetySettings, SafetyStatus, VelocityCommand};
use phantom_core::SettingsError;

use crate::contract::GridGeometry;
use crate::error::PolicyError;
use crate::mirror::{mirror_action, mirror_observation};
use crate::observation::ObservationBuilder;
use crate::policy::{Policy, PolicyOutput};
use crate::task::Task;

/// What one tick of [`CommandPath::tick`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandTick {
    /// The command to send (already through the safety filter).
    pub cmd: VelocityCommand,
    /// Why the safety filter changed it, if it did.
    pub status: SafetyStatus,
    /// The policy's output before safety, when it ran and succeeded, in the robot's frame
    /// (mirrored back when the path is mirrored).
    pub policy: Option<PolicyOutput>,
}

/// Observation builder, safety filter and the last command sent.
#[derive(Debug)]
pub struct CommandPath {
    observation: ObservationBuilder,
    safety: SafetyFilter,
    last: VelocityCommand,
    grid: GridGeometry,
    /// The mirrored observation, when mirrored.
    mirrored: Option<Vec<f32>>,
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
            grid: *grid,
            mirrored: None,
        })
    }

    /// Mirrors the policy's view (observation in, command out) across the robot's x axis, or
    /// stops mirroring. The grid must be centred on the x axis for its flip to be the mirror
    /// image; the caller checks that against the grid's origin.
    pub fn set_mirrored(&mut self, mirrored: bool) {
        self.mirrored = mirrored.then(Vec::new);
    }

    /// Whether the policy's view is mirrored.
    pub fn is_mirrored(&self) -> bool {
        self.mirrored.is_some()
    }

    /// Continues from `cmd`, the command another path sent last (a hand-over between two
    /// policies): the rate limits ramp from it and the next observation's last action is it.
    pub fn continue_from(&mut self, cmd: VelocityCommand, now_ns: u64) {
        self.safety.continue_from(cmd, now_ns);
        self.last = cmd;
    }

    /// The last command sent (robot frame).
    pub fn last_command(&self) -> VelocityCommand {
        self.last
    }

    /// The observation's parts.
    pub fn observation_builder(&self) -> &ObservationBuilder {
        &self.observation
    }

    /// The observation's parts, to write the grid and the waypoint into.
    pub fn observation_mut(&mut self) -> &mut ObservationBuilder {
        &mut self.observation
    }

    /// The observation for this tick: the parts as written, and the last command sent (both
    /// mirrored when the path is).
    pub fn observation(&mut self) -> &[f32] {
        self.observation
            .set_last_action([self.last.v_m_s as f32, self.last.omega_rad_s as f32]);
        match &mut self.mirrored {
            Some(m) => {
                mirror_observation(&self.observation, &self.grid, m);
                m
            }
            None => self.observation.values(),
        }
    }

    /// The last command sent, as the policy sees it (mirrored when the path is).
    pub fn last_action(&self) -> [f32; 2] {
        let a = [self.last.v_m_s as f32, self.last.omega_rad_s as f32];
        if self.is_mirrored() {
            mirror_action(a)
        } else {
            a
        }
    }

    /// The policy's proposal (`None`: it did not run or failed, which proposes zero), in the
    /// policy's frame (mirrored back here when the path is mirrored), through the safety
    /// filter at `now_ns`; the result is the command sent and the next last action.
    pub fn command(
        &mut self,
        proposed: Option<VelocityCommand>,
        now_ns: u64,
    ) -> (VelocityCommand, SafetyStatus) {
        let mut proposed = proposed.unwrap_or(VelocityCommand::ZERO);
        if self.is_mirrored() {
            proposed.omega_rad_s = -proposed.omega_rad_s;
        }
        let (cmd, status) = self.safety.filter(proposed, now_ns);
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
        let mirrored = self.is_mirrored();
        (
            CommandTick {
                cmd,
                status,
                policy: output.map(|mut o| {
                    if mirrored {
                        o.omega_rad_s = -o.omega_rad_s;
                    }
                    o
                }),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::Variant;
    use crate::fixtures::{Fixture, FixtureSizes};

    fn no_inputs() -> SafetySettings {
        SafetySettings {
            required_inputs: Vec::new(),
            ..SafetySettings::default()
        }
    }

    #[test]
    fn a_mirrored_path_runs_the_policy_on_the_mirror_image_and_mirrors_its_command_back() {
        let sizes = FixtureSizes::small();
        let f = Fixture::for_task(Task::ROW_CHANGE, Variant::Lpc, true, &sizes, 11);
        let mut policy =
            Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &f.config).expect("policy");
        let mut path =
            CommandPath::new(Task::ROW_CHANGE, &sizes.grid, true, no_inputs()).expect("path");
        path.set_mirrored(true);
        // A grid with stems on the right only, a waypoint to the right, the last command a
        // right turn.
        let (nx, ny) = (sizes.grid.cells_x as usize, sizes.grid.cells_y as usize);
        for (i, g) in path.observation_mut().grid_mut().iter_mut().enumerate() {
            let iy = (i / nx) % ny;
            *g = if iy < ny / 2 {
                0.1 * (i % 7) as f32
            } else {
                0.0
            };
        }
        path.observation_mut().set_waypoint([1.0, -0.5]);
        path.continue_from(VelocityCommand::new(0.3, -0.8), 0);
        let (tick, err) = path.tick(&mut policy, true, 100_000_000);
        assert!(err.is_none(), "{err:?}");
        let out = tick.policy.expect("ran");

        // The same policy, unmirrored, on the hand-mirrored observation.
        let obs = path.observation_builder().values().to_vec();
        let mut want_obs = obs.clone();
        let n = nx * ny;
        for b in 0..sizes.grid.channels as usize {
            for iy in 0..ny {
                for ix in 0..nx {
                    want_obs[b * n + (ny - 1 - iy) * nx + ix] = obs[b * n + iy * nx + ix];
                }
            }
        }
        let g = sizes.grid.len();
        want_obs[g + 1] = 0.5; // waypoint y
        want_obs[g + 3] = 0.8; // last ω
        let (want, ..) = f.reference_step(&want_obs, [0.3, 0.8]);
        assert!(
            (out.v_m_s - want[0]).abs() < 1e-5 && (out.omega_rad_s + want[1]).abs() < 1e-5,
            "{out:?} vs mirrored {want:?}"
        );
        assert!(out.omega_rad_s != 0.0);
        assert_eq!(
            path.last_action(),
            [tick.cmd.v_m_s as f32, -tick.cmd.omega_rad_s as f32]
        );
    }
}
