//! Row-change heuristic: from the end of one crop row into the next, by a slow, tight turn.
//!
//! The row frame is fixed at the first `step`: origin `o` at the robot, `t` along its heading
//! `θ₀`, `n` to its left, `σ = +1` for a left change, −1 for right, lateral shift
//! `d = (rows_to_skip + 1)·row_spacing`. Phases, each a plain feedback law:
//!
//! 1. **Exit**: follow the line `o + s t` at `exit_speed` until `s ≥ exit_distance`
//!    (`ω = −k_θ e_θ − k_l e_l`, heading and left-lateral errors).
//! 2. **Turn**: a half circle of radius `d/2` about `o + exit_distance t + σ (d/2) n` at the
//!    low `turn_speed`: `ω = σ (v/R + k_l e_r)` with `e_r` the radial error (outside > 0),
//!    until the heading has turned by `π − align_tolerance`.
//! 3. **Align**: turn in place (v = 0) to `θ₀ + π` within `align_tolerance`.
//! 4. **Enter**: follow the next row's line (through `o + exit_distance t + σ d n`, heading
//!    `θ₀ + π`) at `enter_speed` for `enter_distance`.
//! 5. **Done**: zero command.
//!
//! A phase that lasts longer than `phase_timeout_s` ends in **TimedOut** (zero command).
use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::nmpc::RobotState;
use super::reference::wrap;
use crate::settings_error::{positive_finite, SettingsError};

/// Which way the next row lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnDirection {
    /// The next row is to the robot's left.
    Left,
    /// The next row is to the robot's right.
    Right,
}

/// Row-change settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RowChangeSettings {
    /// Distance between row centre lines, m. Default 0.76 (30 in, soybean/corn).
    pub row_spacing_m: f64,
    /// Side of the next row. Default `left`.
    pub direction: TurnDirection,
    /// Rows passed over (0 = the adjacent row). Default 0.
    pub rows_to_skip: u32,
    /// Straight distance driven past the row end before turning, m. Default 0.5.
    pub exit_distance_m: f64,
    /// Speed while exiting, m/s. Default 0.4.
    pub exit_speed_m_s: f64,
    /// Speed while turning, m/s. Default 0.25 (ω ≈ 0.66 rad/s on the 0.38 m half circle).
    pub turn_speed_m_s: f64,
    /// Distance driven into the next row, m. Default 1.0.
    pub enter_distance_m: f64,
    /// Speed while entering, m/s. Default 0.4.
    pub enter_speed_m_s: f64,
    /// Heading-error gain, 1/s. Default 2.0.
    pub k_heading_1_s: f64,
    /// Lateral/radial-error gain, rad/(m·s). Default 3.0.
    pub k_lateral_rad_m_s: f64,
    /// Bound on |ω|, rad/s. Default 2.0.
    pub max_omega_rad_s: f64,
    /// Heading tolerance that ends the turn and the alignment, rad. Default 0.05.
    pub align_tolerance_rad: f64,
    /// Longest a phase may last, s. Default 30.
    pub phase_timeout_s: f64,
}

impl Default for RowChangeSettings {
    fn default() -> Self {
        Self {
            row_spacing_m: 0.76,
            direction: TurnDirection::Left,
            rows_to_skip: 0,
            exit_distance_m: 0.5,
            exit_speed_m_s: 0.4,
            turn_speed_m_s: 0.25,
            enter_distance_m: 1.0,
            enter_speed_m_s: 0.4,
            k_heading_1_s: 2.0,
            k_lateral_rad_m_s: 3.0,
            max_omega_rad_s: 2.0,
            align_tolerance_rad: 0.05,
            phase_timeout_s: 30.0,
        }
    }
}

impl RowChangeSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("row_spacing_m", self.row_spacing_m)?;
        if self.rows_to_skip > 100 {
            return Err(SettingsError::new(
                "rows_to_skip",
                format!("must be <= 100, found {}", self.rows_to_skip),
            ));
        }
        positive_finite("exit_distance_m", self.exit_distance_m)?;
        positive_finite("exit_speed_m_s", self.exit_speed_m_s)?;
        positive_finite("turn_speed_m_s", self.turn_speed_m_s)?;
        positive_finite("enter_distance_m", self.enter_distance_m)?;
        positive_finite("enter_speed_m_s", self.enter_speed_m_s)?;
        positive_finite("k_heading_1_s", self.k_heading_1_s)?;
        positive_finite("k_lateral_rad_m_s", self.k_lateral_rad_m_s)?;
        positive_finite("max_omega_rad_s", self.max_omega_rad_s)?;
        positive_finite("align_tolerance_rad", self.align_tolerance_rad)?;
        positive_finite("phase_timeout_s", self.phase_timeout_s)?;
        Ok(())
    }

    /// Lateral shift between the rows, m.
    pub fn shift_m(&self) -> f64 {
        f64::from(self.rows_to_skip + 1) * self.row_spacing_m
    }
}

/// The state machine's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowChangePhase {
    /// Driving straight out of the row.
    Exit,
    /// On the half circle.
    Turn,
    /// Turning in place onto the next row's heading.
    Align,
    /// Driving into the next row.
    Enter,
    /// Finished; zero command.
    Done,
    /// A phase ran over `phase_timeout_s`; zero command.
    TimedOut,
}

/// One step's command and the phase that produced it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowChangeOutput {
    /// Commanded forward speed, m/s.
    pub v_m_s: f64,
    /// Commanded yaw rate, rad/s.
    pub omega_rad_s: f64,
    /// Phase after this step.
    pub phase: RowChangePhase,
}

#[derive(Debug, Clone, Copy)]
struct Frame {
    origin: [f64; 2],
    theta0_rad: f64,
}

impl Frame {
    /// (along, left) coordinates of `p` in the frame translated by `offset` (along, left).
    fn coords(&self, p: [f64; 2], offset: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta0_rad.sin_cos();
        let (dx, dy) = (p[0] - self.origin[0], p[1] - self.origin[1]);
        [dx * c + dy * s - offset[0], -dx * s + dy * c - offset[1]]
    }
}

/// The row-change expert. Create it at the row end; `step` once per control period.
#[derive(Debug, Clone)]
pub struct RowChange {
    s: RowChangeSettings,
    frame: Option<Frame>,
    phase: RowChangePhase,
    phase_start_ns: Option<u64>,
    /// Heading turned so far in the Turn phase (unwrapped), and the last heading seen.
    turned_rad: f64,
    last_theta_rad: f64,
}

impl RowChange {
    /// A row change with `settings`.
    pub fn new(settings: RowChangeSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        Ok(Self {
            s: settings,
            frame: None,
            phase: RowChangePhase::Exit,
            phase_start_ns: None,
            turned_rad: 0.0,
            last_theta_rad: 0.0,
        })
    }

    /// The current phase.
    pub fn phase(&self) -> RowChangePhase {
        self.phase
    }

    fn enter_phase(&mut self, phase: RowChangePhase, t_ns: u64) {
        self.phase = phase;
        self.phase_start_ns = Some(t_ns);
    }

    /// The command for the pose in `state` (its velocities are not used) at `t_ns`. A
    /// non-finite pose gives a zero command without changing phase.
    pub fn step(&mut self, state: &RobotState, t_ns: u64) -> RowChangeOutput {
        let s = self.s.clone();
        let (p, theta) = ([state.x_m, state.y_m], state.theta_rad);
        let zero = |phase| RowChangeOutput {
            v_m_s: 0.0,
            omega_rad_s: 0.0,
            phase,
        };
        if !(p[0].is_finite() && p[1].is_finite() && theta.is_finite()) {
            return zero(self.phase);
        }
        let frame = *self.frame.get_or_insert(Frame {
            origin: p,
            theta0_rad: theta,
        });
        let phase_start_ns = *self.phase_start_ns.get_or_insert(t_ns);
        if matches!(self.phase, RowChangePhase::Done | RowChangePhase::TimedOut) {
            return zero(self.phase);
        }
        if t_ns.saturating_sub(phase_start_ns) as f64 * 1e-9 > s.phase_timeout_s {
            self.enter_phase(RowChangePhase::TimedOut, t_ns);
            return zero(self.phase);
        }
        let sigma = match s.direction {
            TurnDirection::Left => 1.0,
            TurnDirection::Right => -1.0,
        };
        let d = s.shift_m();
        let theta_next = frame.theta0_rad + PI;
        let clamp_w = |w: f64| w.clamp(-s.max_omega_rad_s, s.max_omega_rad_s);
        let line = |heading: f64, lateral: f64| {
            clamp_w(-s.k_heading_1_s * wrap(theta - heading) - s.k_lateral_rad_m_s * lateral)
        };
        loop {
            match self.phase {
                RowChangePhase::Exit => {
                    let c = frame.coords(p, [0.0, 0.0]);
                    if c[0] >= s.exit_distance_m {
                        self.enter_phase(RowChangePhase::Turn, t_ns);
                        self.turned_rad = 0.0;
                        self.last_theta_rad = theta;
                        continue;
                    }
                    return self.out(s.exit_speed_m_s, line(frame.theta0_rad, c[1]));
                }
                RowChangePhase::Turn => {
                    self.turned_rad += sigma * wrap(theta - self.last_theta_rad);
                    self.last_theta_rad = theta;
                    if self.turned_rad >= PI - s.align_tolerance_rad {
                        self.enter_phase(RowChangePhase::Align, t_ns);
                        continue;
                    }
                    let radius = 0.5 * d;
                    let c = frame.coords(p, [s.exit_distance_m, sigma * radius]);
                    let e_r = c[0].hypot(c[1]) - radius;
                    let v = s.turn_speed_m_s;
                    return self.out(v, clamp_w(sigma * (v / radius + s.k_lateral_rad_m_s * e_r)));
                }
                RowChangePhase::Align => {
                    let e = wrap(theta - theta_next);
                    if e.abs() <= s.align_tolerance_rad {
                        self.enter_phase(RowChangePhase::Enter, t_ns);
                        continue;
                    }
                    return self.out(0.0, clamp_w(-s.k_heading_1_s * e));
                }
                RowChangePhase::Enter => {
                    // Next row's frame: along −t, left −n.
                    let c = frame.coords(p, [s.exit_distance_m, sigma * d]);
                    let (along, left) = (-c[0], -c[1]);
                    if along >= s.enter_distance_m {
                        self.enter_phase(RowChangePhase::Done, t_ns);
                        return zero(self.phase);
                    }
                    return self.out(s.enter_speed_m_s, line(theta_next, left));
                }
                RowChangePhase::Done | RowChangePhase::TimedOut => return zero(self.phase),
            }
        }
    }

    fn out(&self, v_m_s: f64, omega_rad_s: f64) -> RowChangeOutput {
        RowChangeOutput {
            v_m_s,
            omega_rad_s,
            phase: self.phase,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expert::model::{LagModel, LagModelParams};

    /// Drives the lag model with the expert from `start`; returns the final state, the phase
    /// and the largest |ω|/v over the turn.
    fn run(settings: RowChangeSettings, start: [f64; 3]) -> ([f64; 5], RowChangePhase, f64) {
        let model = LagModel::new(LagModelParams::default());
        let mut rc = RowChange::new(settings).expect("valid");
        let mut x = [start[0], start[1], start[2], 0.0, 0.0];
        let mut ratio: f64 = 0.0;
        for i in 0..1000u64 {
            let o = rc.step(&RobotState::from_array(&x), 1 + i * 50_000_000);
            if o.phase == RowChangePhase::Turn {
                ratio = ratio.max(o.omega_rad_s.abs() / o.v_m_s);
            }
            if matches!(o.phase, RowChangePhase::Done | RowChangePhase::TimedOut) {
                return (x, o.phase, ratio);
            }
            x = model.step(&x, &[o.v_m_s, o.omega_rad_s], 0.05, 1);
        }
        (x, rc.phase(), ratio)
    }

    #[test]
    fn ends_in_the_next_row_facing_back() {
        for (direction, skip) in [
            (TurnDirection::Left, 0),
            (TurnDirection::Right, 0),
            (TurnDirection::Left, 1),
        ] {
            let s = RowChangeSettings {
                direction,
                rows_to_skip: skip,
                ..RowChangeSettings::default()
            };
            let d = s.shift_m();
            let theta0 = 0.4;
            let (x, phase, ratio) = run(s, [2.0, -1.0, theta0]);
            assert_eq!(phase, RowChangePhase::Done, "{direction:?} {skip}");
            let f = Frame {
                origin: [2.0, -1.0],
                theta0_rad: theta0,
            };
            let c = f.coords([x[0], x[1]], [0.0, 0.0]);
            let sigma = if direction == TurnDirection::Left {
                1.0
            } else {
                -1.0
            };
            assert!(
                (c[1] - sigma * d).abs() < 0.05,
                "{direction:?} {skip}: lateral {}",
                c[1]
            );
            assert!(c[0] < 0.0, "entered the next row: along {}", c[0]);
            assert!(wrap(x[2] - theta0 - PI).abs() < 0.1, "heading {}", x[2]);
            assert!(ratio > 1.0 / (0.5 * d) * 0.9, "turn is tight: ω/v {ratio}");
        }
    }

    #[test]
    fn times_out_when_the_robot_does_not_move() {
        let mut rc = RowChange::new(RowChangeSettings::default()).expect("valid");
        let pose = RobotState::default();
        assert_eq!(rc.step(&pose, 1).phase, RowChangePhase::Exit);
        let o = rc.step(&pose, 31_000_000_001);
        assert_eq!(
            (o.phase, o.v_m_s, o.omega_rad_s),
            (RowChangePhase::TimedOut, 0.0, 0.0)
        );
    }

    #[test]
    fn validate_names_the_bad_field() {
        let s = RowChangeSettings {
            row_spacing_m: 0.0,
            ..RowChangeSettings::default()
        };
        assert_eq!(
            s.validate().map_err(|e| e.field),
            Err("row_spacing_m".into())
        );
    }
}
