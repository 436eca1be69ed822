//! The field pipeline: the under-canopy and row-change pipelines under the field mission
//! (`phantom_core::field_mission`), which says each tick who drives: the under-canopy policy
//! in a row, the row-change policy (its route fixed from the pose at the row end, mirrored for
//! a right turn) between rows, a scripted recovery, or nothing.
//!
//! Both pipelines take every input (each builds its grid from the cloud: the two models' grids
//! are the same geometry, and a pipeline's grid, observation and safety filter stay its own);
//! only the one driving is ticked. At a hand-over the new one continues from the command the
//! other sent, so the rate limits ramp across the switch. Every command, the policy's or the
//! recovery's, goes through the driving pipeline's safety filter. Each policy command is judged
//! against its model's expert support (`ood_support.json`), in the policy's own frame; the
//! verdict feeds the mission's OOD-streak detector and the counts [`FieldPipeline::ood`]
//! reports.
use phantom_core::field_mission::{
    Drive, FieldMission, FieldMissionSettings, FieldStatus, MissionEvent, MissionInput, StemView,
};
use phantom_core::grid::GridError;
use phantom_core::route::Pose2;
use phantom_core::safety::{SafetyFilter, SafetyStatus, VelocityCommand, ZeroReason};
use phantom_core::SettingsError;
use phantom_msgs::{Imu, OccupancyGrid, Odometry, PointCloud2};
use phantom_policy::Policy;

use super::grid_policy::{
    Cycle, GridPolicyPipeline, GridPolicySettings, InputsSeen, PipelineError,
};
use super::status::CycleStatus;
use super::{NodePipeline, NodeTick};
use phantom_policy::action_support::ActionSupport;

/// One policy of the field pipeline: its pipeline's settings, the loaded policy, and its
/// model's expert support (`None`: none shipped, so its commands are not judged).
#[derive(Debug)]
pub struct FieldPolicy {
    /// The pipeline's settings (grid, safety, variant, conditioning; the row change's route
    /// settings too).
    pub settings: GridPolicySettings,
    /// The loaded, contract-checked policy.
    pub policy: Policy,
    /// Its model's support.
    pub support: Option<ActionSupport>,
}

/// Which of the two pipelines drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Driver {
    /// The under-canopy pipeline.
    Row,
    /// The row-change pipeline.
    Turn,
}

/// Policy commands judged against the support, and how many were out of it, per policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct OodCounts {
    /// Under-canopy commands judged.
    pub row_commands: u64,
    /// Of which out of distribution.
    pub row_ood: u64,
    /// Row-change commands judged.
    pub turn_commands: u64,
    /// Of which out of distribution.
    pub turn_ood: u64,
}

/// One tick of the field pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldCycle {
    /// The driving pipeline's cycle (the command, already safe).
    pub cycle: Cycle,
    /// Who drove.
    pub drive: Drive,
    /// Which pipeline's safety filter the command went through.
    pub driver: Driver,
    /// The mission's state after the tick.
    pub field: FieldStatus,
    /// What happened.
    pub events: Vec<MissionEvent>,
    /// The policy command's verdict, when a policy ran and its support is known.
    pub ood: Option<bool>,
}

/// The pipeline state.
#[derive(Debug)]
pub struct FieldPipeline {
    row: GridPolicyPipeline,
    turn: GridPolicyPipeline,
    row_support: Option<ActionSupport>,
    turn_support: Option<ActionSupport>,
    turn_grid: phantom_core::grid::GridSettings,
    mission: FieldMission,
    stems: phantom_core::field_mission::settings::StemViewSettings,
    driver: Driver,
    pose: Option<Pose2>,
    last_cmd: VelocityCommand,
    last_sent_ns: Option<u64>,
    last_ood: Option<bool>,
    last_stale: Option<String>,
    ood: OodCounts,
    row_settings: GridPolicySettings,
    turn_settings: GridPolicySettings,
    route_refused: Option<SettingsError>,
}

impl FieldPipeline {
    /// The pipeline of `mission` over the under-canopy policy `row` and the row-change
    /// policy `turn` (whose settings' `row_change` are the route's: the field's row spacing).
    pub fn new(
        mission: FieldMissionSettings,
        row: FieldPolicy,
        turn: FieldPolicy,
    ) -> Result<Self, SettingsError> {
        let route = turn.settings.row_change.clone();
        let stems = mission.stems.clone();
        let turn_grid = turn.settings.grid.clone();
        let (row_settings, turn_settings) = (row.settings.clone(), turn.settings.clone());
        Ok(Self {
            row_settings,
            turn_settings,
            route_refused: None,
            mission: FieldMission::new(mission, route)?,
            row: GridPolicyPipeline::new(
                &row.settings,
                phantom_policy::Task::UNDER_CANOPY,
                row.policy,
            )?,
            turn: GridPolicyPipeline::new(
                &turn.settings,
                phantom_policy::Task::ROW_CHANGE,
                turn.policy,
            )?,
            row_support: row.support,
            turn_support: turn.support,
            turn_grid,
            stems,
            driver: Driver::Row,
            pose: None,
            last_cmd: VelocityCommand::ZERO,
            last_sent_ns: None,
            last_ood: None,
            last_stale: None,
            ood: OodCounts::default(),
        })
    }

    fn driving(&self) -> &GridPolicyPipeline {
        match self.driver {
            Driver::Row => &self.row,
            Driver::Turn => &self.turn,
        }
    }

    /// The mission (its phase, route and interventions).
    pub fn mission(&self) -> &FieldMission {
        &self.mission
    }

    /// The policy commands judged so far, and how many were out of distribution.
    pub fn ood(&self) -> OodCounts {
        self.ood
    }

    /// The under-canopy pipeline.
    pub fn row_pipeline(&self) -> &GridPolicyPipeline {
        &self.row
    }

    /// The row-change pipeline.
    pub fn turn_pipeline(&self) -> &GridPolicyPipeline {
        &self.turn
    }

    /// Changes both pipelines' safety limits while running (the row change keeps requiring
    /// odometry).
    pub fn set_safety(
        &mut self,
        safety: &phantom_core::safety::SafetySettings,
    ) -> Result<(), SettingsError> {
        let (mut row, mut turn) = (self.row_settings.clone(), self.turn_settings.clone());
        row.safety = safety.clone();
        turn.safety = safety.clone();
        self.row
            .set_safety(&row, phantom_policy::Task::UNDER_CANOPY)?;
        self.turn
            .set_safety(&turn, phantom_policy::Task::ROW_CHANGE)?;
        (self.row_settings, self.turn_settings) = (row, turn);
        Ok(())
    }

    /// A person resumes the mission after a wait (`None`: it was not waiting).
    pub fn resume(&mut self, now_ns: u64) -> Option<Vec<MissionEvent>> {
        let pose = self.pose?;
        let events = self.mission.resume(now_ns, &pose);
        (!events.is_empty()).then_some(events)
    }

    /// One control tick at `now_ns`. A policy failure becomes a zero command (and the error);
    /// so does a row-change route the settings refuse.
    pub fn tick(&mut self, now_ns: u64) -> (FieldCycle, Option<PipelineError>) {
        let view = self.row.grid().map(|g| StemView::from_grid(g, &self.stems));
        let step = self.mission.step(&MissionInput {
            t_ns: now_ns,
            pose: self.pose,
            stems: view.as_ref(),
            stale: self.last_stale.as_deref(),
            ood: self.last_ood.take(),
            cmd: self.last_cmd,
        });
        let mut drive = step.drive;
        if let Some(r) = &step.route_start {
            if let Err(e) = self
                .turn
                .start_route(&r.start, &r.settings, &self.turn_grid)
            {
                // The mission checks every turn's settings at start-up and clamps the row
                // end; should one still be refused, stop for good and say why each tick:
                // never drive a row change without its route.
                self.route_refused = Some(e);
            }
        }
        let route_error = self.route_refused.clone().map(PipelineError::Route);
        if route_error.is_some() {
            drive = Drive::Stop;
        }
        let want = match drive {
            Drive::RowPolicy => Some(Driver::Row),
            Drive::RowChangePolicy => Some(Driver::Turn),
            Drive::Scripted(_) | Drive::Stop => None,
        };
        if let Some(w) = want.filter(|w| *w != self.driver) {
            self.driver = w;
            if let Some(sent) = self.last_sent_ns {
                let cmd = self.last_cmd;
                match w {
                    Driver::Row => self.row.continue_from(cmd, sent),
                    Driver::Turn => self.turn.continue_from(cmd, sent),
                }
            }
        }
        let p = match self.driver {
            Driver::Row => &mut self.row,
            Driver::Turn => &mut self.turn,
        };
        let (cycle, error) = match drive {
            Drive::RowPolicy | Drive::RowChangePolicy => p.tick(now_ns),
            Drive::Scripted(c) => (p.scripted(c, now_ns), None),
            Drive::Stop => (p.scripted(VelocityCommand::ZERO, now_ns), route_error),
        };
        let mirrored = p.is_mirrored();
        let support = match self.driver {
            Driver::Row => &self.row_support,
            Driver::Turn => &self.turn_support,
        };
        let ood = match (cycle.policy, support) {
            (Some(o), Some(s)) => {
                // The policy's own frame: mirrored back for a right turn.
                let w = if mirrored {
                    -o.omega_rad_s
                } else {
                    o.omega_rad_s
                };
                Some(s.is_ood([o.v_m_s, w]))
            }
            _ => None,
        };
        if let Some(is_ood) = ood {
            let (n, k) = match self.driver {
                Driver::Row => (&mut self.ood.row_commands, &mut self.ood.row_ood),
                Driver::Turn => (&mut self.ood.turn_commands, &mut self.ood.turn_ood),
            };
            *n += 1;
            *k += u64::from(is_ood);
        }
        self.last_ood = ood;
        self.last_cmd = cycle.cmd;
        self.last_sent_ns = Some(now_ns);
        self.last_stale = match cycle.status {
            SafetyStatus::Zeroed(
                ZeroReason::NeverReceived(_)
                | ZeroReason::Stale { .. }
                | ZeroReason::FromTheFuture { .. },
            ) => Some(cycle.status.to_string()),
            _ => None,
        };
        (
            FieldCycle {
                cycle,
                drive,
                driver: self.driver,
                field: self.mission.status(),
                events: step.events,
                ood,
            },
            error,
        )
    }
}

impl NodePipeline for FieldPipeline {
    const INPUTS: &'static [super::NodeInput] = super::GRID_INPUTS;
    fn needs(&self) -> &'static [super::NodeInput] {
        &[super::NodeInput::Cloud]
    }
    /// Both pipelines build their grid.
    fn on_cloud(&mut self, cloud: &PointCloud2, recv_ns: u64) -> Result<(), PipelineError> {
        self.row.on_cloud(cloud, recv_ns)?;
        self.turn.on_cloud(cloud, recv_ns)
    }

    fn on_imu(&mut self, imu: &Imu, recv_ns: u64) -> Result<(), PipelineError> {
        self.row.on_imu(imu, recv_ns)?;
        self.turn.on_imu(imu, recv_ns)
    }

    /// The mission's pose, and both pipelines'.
    fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        let pose = super::planar_pose(&odom.pose.pose);
        if pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite() {
            self.pose = Some(pose);
        }
        self.row.on_odom(odom, recv_ns);
        self.turn.on_odom(odom, recv_ns);
    }

    fn restore_receive_times(&mut self, seen: &InputsSeen) {
        self.row.restore_receive_times(seen);
        self.turn.restore_receive_times(seen);
    }

    /// The under-canopy pipeline's grid (the one the row end is judged on).
    fn write_grid_msg(&self, msg: &mut OccupancyGrid) -> Result<(), GridError> {
        self.row.write_grid_msg(msg)
    }

    /// The under-canopy model's (the row-change model's must agree: the field node checks).
    fn control_rate_hz(&self) -> f32 {
        self.row.control_rate_hz()
    }

    /// The driving pipeline's.
    fn latent(&self) -> &[f32] {
        self.driving().latent()
    }

    /// The driving pipeline's.
    fn safety(&self) -> &SafetyFilter {
        self.driving().safety()
    }

    /// Latches both safety filters.
    fn stop(&mut self) -> VelocityCommand {
        self.turn.stop();
        self.row.stop()
    }

    fn node_tick(&mut self, now_ns: u64) -> NodeTick {
        let (fc, error) = self.tick(now_ns);
        NodeTick {
            status: CycleStatus::of_field(&fc, now_ns, None),
            cycle: fc.cycle,
            error,
            events: fc.events,
        }
    }

    fn resume_at(&mut self, now_ns: u64) -> Option<Vec<MissionEvent>> {
        self.resume(now_ns)
    }

    fn extra_diagnostics(&self) -> Vec<(String, String)> {
        let o = self.ood;
        vec![(
            "ood_commands".to_owned(),
            format!(
                "row {}/{}, row change {}/{}",
                o.row_ood, o.row_commands, o.turn_ood, o.turn_commands
            ),
        )]
    }
}
