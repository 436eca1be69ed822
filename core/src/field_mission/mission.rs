//! The field mission's phase machine: row → row end → row change → next row (the other way)
//! → ... → the end of the last row, with failure detection, one recovery, and waits for a
//! person. Pure and time-injected: each [`FieldMission::step`] takes the tick's time, pose,
//! stems and command verdicts and says which controller drives.
//!
//! Phases: **row** (the under-canopy policy; row end, stuck, proximity, lost row, OOD
//! streak watched), **row change** (the row-change policy on a route fixed from the pose at
//! the row end, mirrored for a right turn; done at the route's goal; stuck, proximity, OOD
//! streak, time-out, straying from the route and entering another row watched), **recovery**
//! (back off straight, in a row turn in place to the row's axis, then retry the phase),
//! **holding** (inputs stale or missing: still, resumes by itself when they return),
//! **waiting** (for a person: an intervention, logged with where and why;
//! [`FieldMission::resume`] continues) and **done**. The first failure of a phase gets the recovery; a failure within
//! `recovery.clear_after_m` of the retry waits for a person, as does holding longer than
//! `watch.stale_wait_s`.
//!
//! The recovery re-aligns with the rows as the grid sees them (the fitted direction of the
//! stems on either side); without stems, with the row's axis from odometry: the heading at the
//! first pose (start the robot aligned with the first row), turned by π at each row change.
use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::lost_row::LostRowDetector;
use super::ood_streak::OodStreak;
use super::proximity::ProximityDetector;
use super::row_end::RowEndDetector;
use super::settings::FieldMissionSettings;
use super::stems::StemView;
use super::stuck::StuckDetector;
use crate::expert::TurnDirection;
use crate::route::Pose2;
use crate::row_change_route::{RowChangeRoute, RowChangeRouteSettings};
use crate::safety::VelocityCommand;
use crate::SettingsError;

/// The mission's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Following a row (under-canopy policy).
    Row,
    /// Changing rows (row-change policy).
    RowChange,
    /// The recovery after a failure (back off, re-align, then retry).
    Recovery,
    /// Inputs stale or missing: holding still until they return.
    Holding,
    /// Waiting for a person (an intervention).
    Waiting,
    /// The last row's end reached.
    Done,
}

impl Phase {
    /// Its name on `/phantom/status`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Row => "row",
            Self::RowChange => "row_change",
            Self::Recovery => "recovery",
            Self::Holding => "holding",
            Self::Waiting => "waiting",
            Self::Done => "done",
        }
    }
}

/// Why a phase failed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Motion commanded, none measured.
    Stuck,
    /// Stems too close to the body, repeatedly.
    StemProximity,
    /// No stems on either side over a distance.
    LostRow,
    /// A streak of out-of-distribution commands.
    OodStreak,
    /// Inputs stale or missing for longer than the wait (what the safety filter said).
    StaleInputs(String),
    /// The row change took too long.
    RowChangeTimeout,
    /// The robot strayed from the row change's route.
    RowChangeStrayed,
    /// The row change took the robot into another row than the next.
    RowChangeWrongRow,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Stuck => write!(f, "stuck: motion commanded, none measured"),
            Self::StemProximity => write!(f, "repeatedly too close to the stems"),
            Self::LostRow => write!(f, "lost the row: no stems on either side"),
            Self::OodStreak => write!(f, "a streak of out-of-distribution commands"),
            Self::StaleInputs(why) => write!(f, "inputs stale: {why}"),
            Self::RowChangeTimeout => write!(f, "the row change timed out"),
            Self::RowChangeStrayed => write!(f, "strayed from the row change's route"),
            Self::RowChangeWrongRow => write!(
                f,
                "the row change entered the wrong row (over half a row spacing off the next \
                 row's centre line)"
            ),
        }
    }
}

/// A wait for a person: where, when and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intervention {
    /// When, ns.
    pub t_ns: u64,
    /// Where (odometry frame), m.
    pub x_m: f64,
    /// Where (odometry frame), m.
    pub y_m: f64,
    /// Why.
    pub reason: String,
    /// The phase that failed (`row`, `row_change`).
    pub phase: String,
    /// The row being driven (0-based).
    pub row: u32,
}

/// Which controller drives this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The under-canopy policy.
    RowPolicy,
    /// The row-change policy, on the route of the last [`RouteStart`].
    RowChangePolicy,
    /// A scripted command (the recovery), robot frame.
    Scripted(VelocityCommand),
    /// Zero.
    Stop,
}

/// A row change's route, to fix in the row-change pipeline exactly as the mission did.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteStart {
    /// The pose at the row end (odometry frame).
    pub start: Pose2,
    /// The route's settings: the spacing times (1 + skip), the side, the row end ahead.
    pub settings: RowChangeRouteSettings,
}

/// Something that happened at a tick, for the log and the report's markers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissionEvent {
    /// Row `row`'s end detected at (x, y).
    RowEnd {
        /// The row.
        row: u32,
        /// Where, m.
        at: [f64; 2],
    },
    /// A row change started (to the given side).
    RowChangeStarted {
        /// From row.
        row: u32,
        /// Its side.
        direction: TurnDirection,
        /// Where, m.
        at: [f64; 2],
    },
    /// Row `row` entered at (x, y).
    RowEntered {
        /// The row.
        row: u32,
        /// Where, m.
        at: [f64; 2],
    },
    /// A phase failed; the recovery starts.
    Recovering {
        /// Why.
        reason: String,
        /// Where, m.
        at: [f64; 2],
    },
    /// The recovery is over; the phase is retried.
    Retrying,
    /// A wait for a person.
    Intervention(Intervention),
    /// A person resumed the mission.
    Resumed,
    /// The last row's end reached.
    Done {
        /// Where, m.
        at: [f64; 2],
    },
}

/// One tick's inputs.
#[derive(Debug, Clone, Copy)]
pub struct MissionInput<'a> {
    /// Tick time, ns.
    pub t_ns: u64,
    /// The latest odometry pose (`None` before the first).
    pub pose: Option<Pose2>,
    /// The latest grid's stems (`None` before the first grid).
    pub stems: Option<&'a StemView>,
    /// Why the safety filter zeroed the last command for a stale or missing input, if it did.
    pub stale: Option<&'a str>,
    /// Whether the last policy command was out of distribution (`None`: none ran, or no
    /// support to judge by).
    pub ood: Option<bool>,
    /// The last command sent.
    pub cmd: VelocityCommand,
}

/// One tick's decision.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionStep {
    /// Who drives.
    pub drive: Drive,
    /// A row change starting: fix its route (before ticking the row-change policy).
    pub route_start: Option<RouteStart>,
    /// What happened.
    pub events: Vec<MissionEvent>,
}

/// The mission's state on `/phantom/status` (the `field` member).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldStatus {
    /// The phase.
    pub phase: Phase,
    /// The row being driven, 0-based (rows driven before it).
    pub row: u32,
    /// Rows to drive.
    pub rows: u32,
    /// The corridor, 0-based, counted from the first (rows skipped included).
    pub corridor: u32,
    /// The next (or current) row change's side.
    pub turn: TurnDirection,
    /// Odometry distance driven in all, m.
    pub distance_m: f64,
    /// Odometry distance driven in the current row, m.
    pub row_distance_m: f64,
    /// Why the robot is recovering, holding or waiting.
    pub reason: Option<String>,
    /// Recoveries started.
    pub recoveries: u32,
    /// Waits for a person.
    pub interventions: u32,
    /// The latest of them.
    pub last_intervention: Option<Intervention>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RecoveryStep {
    BackOff {
        from: [f64; 2],
    },
    Realign,
    /// At a row's entry: face the centre line before the under-canopy policy drives (not a
    /// failure's recovery).
    EntryAlign,
}

/// The mission.
#[derive(Debug, Clone)]
pub struct FieldMission {
    s: FieldMissionSettings,
    route_base: RowChangeRouteSettings,
    phase: Phase,
    /// The driving phase (row or row change) a recovery, hold or wait returns to.
    driving: Phase,
    row: u32,
    corridor: u32,
    distance_m: f64,
    row_distance_m: f64,
    first_row_m: Option<f64>,
    last_pose: Option<Pose2>,
    row_axis_rad: Option<f64>,
    route: Option<RowChangeRoute>,
    phase_since_ns: u64,
    recovery: Option<RecoveryStep>,
    recovery_used: bool,
    retry_at_m: f64,
    reason: Option<String>,
    recoveries: u32,
    interventions: Vec<Intervention>,
    stuck: StuckDetector,
    proximity: ProximityDetector,
    lost_row: LostRowDetector,
    ood: OodStreak,
    row_end: RowEndDetector,
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl FieldMission {
    /// A mission of `settings` whose row changes use `route` (its `row_spacing_m` the
    /// field's; the side, the row end and the skip are set per turn), starting in the first
    /// row.
    pub fn new(
        settings: FieldMissionSettings,
        route: RowChangeRouteSettings,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        route
            .validate()
            .map_err(|e| SettingsError::new(format!("row_change.{}", e.field), e.reason))?;
        // Every turn's route: the spacing times (skip + 1).
        let turn = RowChangeRouteSettings {
            row_spacing_m: route.row_spacing_m * f64::from(settings.skip + 1),
            ..route.clone()
        };
        turn.validate().map_err(|e| {
            SettingsError::new(
                "skip",
                format!(
                    "{} rows skipped at {} m make a {} m turn: {}",
                    settings.skip, route.row_spacing_m, turn.row_spacing_m, e.reason
                ),
            )
        })?;
        Ok(Self {
            s: settings,
            route_base: route,
            phase: Phase::Row,
            driving: Phase::Row,
            row: 0,
            corridor: 0,
            distance_m: 0.0,
            row_distance_m: 0.0,
            first_row_m: None,
            last_pose: None,
            row_axis_rad: None,
            route: None,
            phase_since_ns: 0,
            recovery: None,
            recovery_used: false,
            retry_at_m: 0.0,
            reason: None,
            recoveries: 0,
            interventions: Vec::new(),
            stuck: StuckDetector::default(),
            proximity: ProximityDetector::default(),
            lost_row: LostRowDetector::default(),
            ood: OodStreak::default(),
            row_end: RowEndDetector::default(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &FieldMissionSettings {
        &self.s
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The current row change's route (the latest one fixed).
    pub fn route(&self) -> Option<&RowChangeRoute> {
        self.route.as_ref()
    }

    /// Every wait for a person so far.
    pub fn interventions(&self) -> &[Intervention] {
        &self.interventions
    }

    /// The side of row `row`'s turn: the first turn's, alternating.
    pub fn turn_of(&self, row: u32) -> TurnDirection {
        match (self.s.first_turn, row.is_multiple_of(2)) {
            (d, true) => d,
            (TurnDirection::Left, false) => TurnDirection::Right,
            (TurnDirection::Right, false) => TurnDirection::Left,
        }
    }

    /// The state on `/phantom/status`.
    pub fn status(&self) -> FieldStatus {
        FieldStatus {
            phase: self.phase,
            row: self.row,
            rows: self.s.rows,
            corridor: self.corridor,
            turn: self.turn_of(self.row),
            distance_m: self.distance_m,
            row_distance_m: self.row_distance_m,
            reason: self.reason.clone(),
            recoveries: self.recoveries,
            interventions: u32::try_from(self.interventions.len()).unwrap_or(u32::MAX),
            last_intervention: self.interventions.last().cloned(),
        }
    }

    fn reset_detectors(&mut self) {
        self.stuck.reset();
        self.proximity.reset();
        self.lost_row.reset();
        self.ood.reset();
        self.row_end.reset();
    }

    fn drive_of(phase: Phase) -> Drive {
        match phase {
            Phase::Row => Drive::RowPolicy,
            Phase::RowChange => Drive::RowChangePolicy,
            _ => Drive::Stop,
        }
    }

    /// One tick.
    pub fn step(&mut self, input: &MissionInput<'_>) -> MissionStep {
        let mut out = MissionStep {
            drive: Drive::Stop,
            route_start: None,
            events: Vec::new(),
        };
        let t = input.t_ns;
        let mut driven_m = 0.0;
        if let Some(p) = input.pose {
            if let Some(last) = self.last_pose {
                driven_m = (p.x_m - last.x_m).hypot(p.y_m - last.y_m);
            }
            self.last_pose = Some(p);
            self.row_axis_rad.get_or_insert(p.yaw_rad);
        }
        self.distance_m += driven_m;
        if self.driving == Phase::Row {
            self.row_distance_m += driven_m;
        }
        if matches!(self.phase, Phase::Done | Phase::Waiting) {
            return out;
        }
        let missing = input.stale.map(str::to_owned).or_else(|| {
            if input.pose.is_none() {
                Some("no odometry yet".to_owned())
            } else if input.stems.is_none() {
                Some("no grid yet".to_owned())
            } else {
                None
            }
        });
        let (Some(pose), Some(view), None) = (input.pose, input.stems, missing.as_ref()) else {
            let why = missing.unwrap_or_default();
            if self.phase != Phase::Holding {
                self.phase = Phase::Holding;
                self.phase_since_ns = t;
            } else if t.saturating_sub(self.phase_since_ns)
                >= (self.s.watch.stale_wait_s * 1e9) as u64
            {
                let at = self.last_pose.unwrap_or_default();
                self.wait_for_person(Failure::StaleInputs(why), t, &at, &mut out);
                return out;
            }
            self.reason = Some(why);
            return out;
        };
        if self.phase == Phase::Holding {
            // Inputs are back: carry on with what was being done. A recovery cut short is a
            // retry of its phase, with the detectors reset as at any retry: the one that
            // failed is still full, and would fail the phase again at once (measured in
            // MuJoCo with a lagging simulator: four recoveries within a second).
            self.reason = None;
            if self.recovery.take().is_some() {
                self.retry_at_m = self.distance_m;
                self.enter(self.driving, t);
                out.events.push(MissionEvent::Retrying);
            } else {
                self.phase = self.driving;
                self.stuck.reset();
            }
        }
        match self.phase {
            Phase::Row => self.row_tick(t, &pose, view, driven_m, input, &mut out),
            Phase::RowChange => self.row_change_tick(t, &pose, input, &mut out),
            Phase::Recovery => self.recovery_tick(t, &pose, Some(view), &mut out),
            _ => {}
        }
        out
    }

    fn row_tick(
        &mut self,
        t: u64,
        pose: &Pose2,
        view: &StemView,
        driven_m: f64,
        input: &MissionInput<'_>,
        out: &mut MissionStep,
    ) {
        let at = [pose.x_m, pose.y_m];
        if let Some(end) =
            self.row_end
                .update(view, self.row_distance_m, self.first_row_m, &self.s.row_end)
        {
            out.events.push(MissionEvent::RowEnd { row: self.row, at });
            self.first_row_m.get_or_insert(self.row_distance_m);
            if self.row + 1 >= self.s.rows {
                self.phase = Phase::Done;
                self.driving = Phase::Done;
                out.events.push(MissionEvent::Done { at });
                return;
            }
            let direction = self.turn_of(self.row);
            let settings = RowChangeRouteSettings {
                row_spacing_m: self.route_base.row_spacing_m * f64::from(self.s.skip + 1),
                direction,
                row_end_ahead_m: end.last_stem_ahead_m.clamp(-2.0, 10.0),
                ..self.route_base.clone()
            };
            self.route = Some(RowChangeRoute::from_start(pose, &settings));
            out.route_start = Some(RouteStart {
                start: *pose,
                settings,
            });
            self.enter(Phase::RowChange, t);
            out.events.push(MissionEvent::RowChangeStarted {
                row: self.row,
                direction,
                at,
            });
            out.drive = Drive::RowChangePolicy;
            return;
        }
        let failure = if self.stuck.update(t, pose, input.cmd.v_m_s, &self.s.stuck) {
            Some(Failure::Stuck)
        } else if self
            .proximity
            .update(t, view.rows_too_close, &self.s.proximity)
        {
            Some(Failure::StemProximity)
        } else if self
            .lost_row
            .update(view, driven_m, self.s.watch.lost_row_m)
        {
            Some(Failure::LostRow)
        } else if self.ood.update(input.ood, self.s.watch.max_ood_streak) {
            Some(Failure::OodStreak)
        } else {
            None
        };
        match failure {
            Some(f) => self.fail(f, t, pose, out),
            None => out.drive = Drive::RowPolicy,
        }
    }

    fn row_change_tick(
        &mut self,
        t: u64,
        pose: &Pose2,
        input: &MissionInput<'_>,
        out: &mut MissionStep,
    ) {
        let Some(route) = &mut self.route else {
            // Unreachable by construction (a row change starts with its route); hold.
            self.reason = Some("row change without a route".into());
            return;
        };
        route.update(pose);
        let goal = *route.waypoints().last().unwrap_or(&[pose.x_m, pose.y_m]);
        let at_goal = route.next_index() + 1 == route.waypoints().len()
            && (goal[0] - pose.x_m).hypot(goal[1] - pose.y_m) <= self.s.watch.row_change_done_m;
        let strayed = route.distance_m([pose.x_m, pose.y_m]) > self.s.watch.row_change_stray_m;
        let past_m = self.s.watch.row_change_wrong_row_past_m;
        let wrong_row = past_m > 0.0
            && route
                .next_row_offset_m([pose.x_m, pose.y_m], past_m)
                .is_some_and(|o| o.abs() > 0.5 * self.route_base.row_spacing_m);
        if at_goal {
            self.enter_next_row(t, pose, out);
            let err = input.stems.and_then(|v| self.recentre_error(v));
            if err.is_some_and(|e| e.abs() > self.s.watch.entry_align_rad) {
                self.phase = Phase::Recovery;
                self.recovery = Some(RecoveryStep::EntryAlign);
                self.recovery_tick(t, pose, input.stems, out);
            }
            return;
        }
        let timeout_ns = (self.s.watch.row_change_timeout_s * 1e9) as u64;
        let failure = if self.stuck.update(t, pose, input.cmd.v_m_s, &self.s.stuck) {
            Some(Failure::Stuck)
        } else if self.proximity.update(
            t,
            input.stems.is_some_and(|v| v.too_close > 0),
            &self.s.proximity,
        ) {
            Some(Failure::StemProximity)
        } else if self.ood.update(input.ood, self.s.watch.max_ood_streak) {
            Some(Failure::OodStreak)
        } else if wrong_row {
            Some(Failure::RowChangeWrongRow)
        } else if strayed {
            Some(Failure::RowChangeStrayed)
        } else if t.saturating_sub(self.phase_since_ns) >= timeout_ns {
            Some(Failure::RowChangeTimeout)
        } else {
            None
        };
        match failure {
            Some(f) => self.fail(f, t, pose, out),
            None => out.drive = Drive::RowChangePolicy,
        }
    }

    fn recovery_tick(
        &mut self,
        t: u64,
        pose: &Pose2,
        view: Option<&StemView>,
        out: &mut MissionStep,
    ) {
        let r = &self.s.recovery;
        let timed_out = t.saturating_sub(self.phase_since_ns) >= (r.step_timeout_s * 1e9) as u64;
        match self.recovery {
            Some(RecoveryStep::BackOff { from }) => {
                let backed = (pose.x_m - from[0]).hypot(pose.y_m - from[1]);
                if backed < r.backoff_m && !timed_out {
                    out.drive = Drive::Scripted(VelocityCommand::new(-r.backoff_v_m_s, 0.0));
                    return;
                }
                if self.driving == Phase::Row {
                    self.recovery = Some(RecoveryStep::Realign);
                    self.phase_since_ns = t;
                    return self.recovery_tick(t, pose, view, out);
                }
            }
            Some(step @ (RecoveryStep::Realign | RecoveryStep::EntryAlign)) => {
                // Without stems, the row's axis from odometry.
                let err = view
                    .and_then(|v| self.recentre_error(v))
                    .unwrap_or_else(|| {
                        wrap(self.row_axis_rad.unwrap_or(pose.yaw_rad) - pose.yaw_rad)
                    });
                if err.abs() > r.realign_tolerance_rad && !timed_out {
                    let w = r.realign_omega_rad_s.copysign(err);
                    out.drive = Drive::Scripted(VelocityCommand::new(0.0, w));
                    return;
                }
                if step == RecoveryStep::EntryAlign {
                    self.recovery = None;
                    self.enter(Phase::Row, t);
                    out.drive = Drive::RowPolicy;
                    return;
                }
            }
            None => {}
        }
        // Retry the phase.
        self.recovery = None;
        self.reason = None;
        self.retry_at_m = self.distance_m;
        let phase = self.driving;
        self.enter(phase, t);
        out.events.push(MissionEvent::Retrying);
        out.drive = Self::drive_of(phase);
    }

    /// Re-centring: the turn that faces the corridor's centre line `recentre_lookahead_m`
    /// ahead, along the rows as the grid sees them (a curved row's axis turns), rad (`None`
    /// without a fitted row direction).
    fn recentre_error(&self, v: &StemView) -> Option<f64> {
        let h = v.row_heading_rad?;
        Some(
            h + v
                .centre_offset_m
                .map_or(0.0, |c| c.atan2(self.s.recovery.recentre_lookahead_m)),
        )
    }

    fn enter(&mut self, phase: Phase, t: u64) {
        self.phase = phase;
        self.driving = phase;
        self.phase_since_ns = t;
        self.reset_detectors();
    }

    fn enter_next_row(&mut self, t: u64, pose: &Pose2, out: &mut MissionStep) {
        self.row += 1;
        self.corridor += self.s.skip + 1;
        self.row_distance_m = 0.0;
        self.row_axis_rad = self.row_axis_rad.map(|a| wrap(a + PI));
        self.enter(Phase::Row, t);
        out.events.push(MissionEvent::RowEntered {
            row: self.row,
            at: [pose.x_m, pose.y_m],
        });
        out.drive = Drive::RowPolicy;
    }

    fn fail(&mut self, f: Failure, t: u64, pose: &Pose2, out: &mut MissionStep) {
        let cleared = self.distance_m - self.retry_at_m >= self.s.recovery.clear_after_m;
        if self.recovery_used && !cleared {
            self.wait_for_person(f, t, pose, out);
            return;
        }
        self.recovery_used = true;
        self.recoveries += 1;
        self.reason = Some(f.to_string());
        out.events.push(MissionEvent::Recovering {
            reason: f.to_string(),
            at: [pose.x_m, pose.y_m],
        });
        self.phase = Phase::Recovery;
        self.phase_since_ns = t;
        self.recovery = Some(RecoveryStep::BackOff {
            from: [pose.x_m, pose.y_m],
        });
        self.recovery_tick(t, pose, None, out);
    }

    fn wait_for_person(&mut self, f: Failure, t: u64, pose: &Pose2, out: &mut MissionStep) {
        let i = Intervention {
            t_ns: t,
            x_m: pose.x_m,
            y_m: pose.y_m,
            reason: f.to_string(),
            phase: self.driving.name().to_owned(),
            row: self.row,
        };
        self.reason = Some(format!("waiting for a person: {f}"));
        self.interventions.push(i.clone());
        out.events.push(MissionEvent::Intervention(i));
        self.phase = Phase::Waiting;
        self.phase_since_ns = t;
        self.recovery = None;
        out.drive = Drive::Stop;
    }

    /// A person has helped and resumes the mission at `t_ns`, the robot at `pose`: a wait
    /// in a row continues the row; one in a row change continues in the next row (the person
    /// finished the turn). Anything but a wait is left as it is.
    pub fn resume(&mut self, t_ns: u64, pose: &Pose2) -> Vec<MissionEvent> {
        if self.phase != Phase::Waiting {
            return Vec::new();
        }
        let mut out = MissionStep {
            drive: Drive::Stop,
            route_start: None,
            events: vec![MissionEvent::Resumed],
        };
        self.reason = None;
        self.recovery_used = false;
        self.last_pose = Some(*pose);
        if self.driving == Phase::RowChange {
            self.enter_next_row(t_ns, pose, &mut out);
        } else {
            self.enter(Phase::Row, t_ns);
        }
        out.events
    }
}
