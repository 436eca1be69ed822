//! The NMPC waypoint follower: reference handling, warm start, braking, around [`Ocp`].
use super::model::{Input, State};
use super::ocp::{Ocp, OcpBuildError, Trajectory};
use super::reference::{RefPoint, ReferenceError, ReferencePath};
use super::settings::{NmpcSettings, SqpMode};
use super::status::{BrakeReason, NmpcStatus};
use crate::route::RouteUpdate;
use crate::settings_error::SettingsError;

/// The robot state the NMPC starts from (odometry: pose and body velocities).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RobotState {
    /// Position x, m.
    pub x_m: f64,
    /// Position y, m.
    pub y_m: f64,
    /// Heading, rad (any branch).
    pub theta_rad: f64,
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Yaw rate, rad/s.
    pub omega_rad_s: f64,
}

impl RobotState {
    /// As the model's state vector.
    pub fn to_array(&self) -> State {
        [
            self.x_m,
            self.y_m,
            self.theta_rad,
            self.v_m_s,
            self.omega_rad_s,
        ]
    }

    /// From the model's state vector.
    pub fn from_array(x: &State) -> Self {
        Self {
            x_m: x[0],
            y_m: x[1],
            theta_rad: x[2],
            v_m_s: x[3],
            omega_rad_s: x[4],
        }
    }
}

/// One step's command and what produced it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmpcOutput {
    /// Commanded forward speed, m/s; always finite.
    pub v_m_s: f64,
    /// Commanded yaw rate, rad/s; always finite.
    pub omega_rad_s: f64,
    /// Solved, or braking and why.
    pub status: NmpcStatus,
}

/// Why an [`NmpcExpert`] could not be created.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NmpcError {
    /// A setting is out of range.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// The QP could not be set up.
    #[error(transparent)]
    Build(#[from] OcpBuildError),
}

/// The NMPC waypoint-following expert. `step` once per control period.
#[derive(Debug)]
pub struct NmpcExpert {
    ocp: Ocp,
    path: Option<ReferencePath>,
    /// The waypoints `path` was sampled from, to tell a republished route from a new one.
    waypoints: Vec<[f64; 2]>,
    cursor: usize,
    window: Vec<RefPoint>,
    guess: Option<Trajectory>,
    /// The commands this expert gave, newest first: the previous one bounds the next one's
    /// rate, and under a transport delay the robot is still executing the older ones
    /// ([`Ocp::delay_steps`] + 1 of them; at rest before the first step).
    sent: Vec<Input>,
    last_t_ns: Option<u64>,
}

impl NmpcExpert {
    /// An expert with `settings`, no waypoints yet (it brakes until it has some).
    pub fn new(settings: &NmpcSettings) -> Result<Self, NmpcError> {
        settings.validate()?;
        let ocp = Ocp::new(settings)?;
        let sent = vec![[0.0; 2]; ocp.delay_steps() + 1];
        Ok(Self {
            ocp,
            path: None,
            waypoints: Vec::new(),
            cursor: 0,
            window: Vec::with_capacity(settings.horizon + 1),
            guess: None,
            sent,
            last_t_ns: None,
        })
    }

    /// The previous command.
    fn last_u(&self) -> Input {
        self.sent[0]
    }

    /// Records `u` as given and returns it.
    fn send(&mut self, u: Input) -> Input {
        self.sent.rotate_right(1);
        self.sent[0] = u;
        u
    }

    /// The settings.
    pub fn settings(&self) -> &NmpcSettings {
        self.ocp.settings()
    }

    /// Follows the polyline through `waypoints` (`[x_m, y_m]`, at least two distinct),
    /// sampled every `v_ref·dt`; the robot should be near its start. The waypoints already
    /// being followed leave everything as it is ([`RouteUpdate::Unchanged`]: planners
    /// republish an unchanged route, and restarting the solver each time makes the robot
    /// stop and turn back once a second). Other waypoints replace the path, followed from its
    /// start; the next step still warm-starts from the last solution, shifted one step, as
    /// any step does (the robot's motion does not jump because its route did).
    pub fn set_waypoints(&mut self, waypoints: &[[f64; 2]]) -> Result<RouteUpdate, ReferenceError> {
        if self.path.is_some() && self.waypoints == waypoints {
            return Ok(RouteUpdate::Unchanged);
        }
        let s = self.ocp.settings();
        let path = ReferencePath::from_waypoints(waypoints, s.reference_spacing_m(), s.v_ref_m_s)?;
        self.path = Some(path);
        self.waypoints = waypoints.to_vec();
        self.cursor = 0;
        Ok(RouteUpdate::Replaced)
    }

    /// The sampled path, if any.
    pub fn path(&self) -> Option<&ReferencePath> {
        self.path.as_ref()
    }

    /// The horizon's reference used by the last step (N + 1 samples; empty before one).
    pub fn reference_window(&self) -> &[RefPoint] {
        &self.window
    }

    /// The predicted trajectory of the last successful step.
    pub fn prediction(&self) -> Option<&Trajectory> {
        self.guess.as_ref()
    }

    /// The command for `state` at `t_ns`.
    pub fn step(&mut self, state: &RobotState, t_ns: u64) -> NmpcOutput {
        let s = self.ocp.settings().clone();
        let stale_ns = (s.stale_after_s * 1e9) as u64;
        if self
            .last_t_ns
            .is_some_and(|t| t_ns < t || t_ns - t > stale_ns)
        {
            self.guess = None;
        }
        self.last_t_ns = Some(t_ns);
        let x0 = state.to_array();
        if !x0.iter().all(|v| v.is_finite()) {
            return self.brake(BrakeReason::NonFiniteState);
        }
        let Some(path) = &self.path else {
            return self.brake(BrakeReason::NoReference);
        };
        self.cursor = path.project(x0[0], x0[1], self.cursor, s.projection_lookahead);
        path.window(self.cursor, s.horizon + 1, x0[2], &mut self.window);
        let last = path.points().len() - 1;
        let end = path.points()[last];
        if self.cursor == last && (x0[0] - end.x_m).hypot(x0[1] - end.y_m) < s.goal_tolerance_m {
            return self.brake(BrakeReason::GoalReached);
        }
        let mut traj = match self.guess.take() {
            Some(mut g) => {
                g.shift(self.ocp.model(), s.dt_s, s.integrator_substeps);
                // Odometry may have wrapped θ since the last step: move the guess with it.
                let turns = ((x0[2] - g.x[0][2]) / std::f64::consts::TAU).round();
                if turns != 0.0 {
                    g.x.iter_mut()
                        .for_each(|x| x[2] += turns * std::f64::consts::TAU);
                }
                g.x[0] = x0;
                g
            }
            None => Trajectory::from_reference(&x0, &self.window),
        };
        let (iterations, tol) = match s.mode {
            SqpMode::Rti => (1, 0.0),
            SqpMode::Converge => (s.converge_max_iterations, s.converge_step_tolerance),
        };
        let outcome =
            self.ocp
                .solve_delayed(&x0, &self.sent, &self.window, &mut traj, iterations, tol);
        if let Some(f) = outcome.failure {
            return self.brake(BrakeReason::Solver(f));
        }
        // The QP honours the bounds to its tolerance; clamp so the output does exactly.
        let u = self.limit(traj.u[0]);
        self.send(u);
        self.guess = Some(traj);
        NmpcOutput {
            v_m_s: u[0],
            omega_rad_s: u[1],
            status: NmpcStatus::Solved(outcome),
        }
    }

    /// `u` clamped to the bounds and to the rate limits from the last command.
    fn limit(&self, u: Input) -> Input {
        let s = self.ocp.settings();
        let (dv, dw) = (s.dv_max_m_s(), s.domega_max_rad_s());
        let last = self.last_u();
        let v = u[0]
            .clamp(last[0] - dv, last[0] + dv)
            .clamp(s.v_min_m_s, s.v_max_m_s);
        let w = u[1]
            .clamp(last[1] - dw, last[1] + dw)
            .clamp(-s.omega_max_rad_s, s.omega_max_rad_s);
        [v, w]
    }

    /// Decelerates both axes toward zero by at most the rate limits; drops the warm start.
    fn brake(&mut self, reason: BrakeReason) -> NmpcOutput {
        let s = self.ocp.settings();
        let toward_zero = |u: f64, du: f64| {
            if !u.is_finite() {
                0.0
            } else {
                u.signum() * (u.abs() - du).max(0.0)
            }
        };
        let last = self.last_u();
        let u = self.send([
            toward_zero(last[0], s.dv_max_m_s()),
            toward_zero(last[1], s.domega_max_rad_s()),
        ]);
        self.guess = None;
        NmpcOutput {
            v_m_s: u[0],
            omega_rad_s: u[1],
            status: NmpcStatus::Braking(reason),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expert::model::LagModel;
    use crate::expert::ocp::ocp_cost;
    use crate::expert::reference::ReferencePath;
    use crate::expert::status::QpFailure;

    const DT_NS: u64 = 200_000_000;

    fn follow(settings: &NmpcSettings, start: State, steps: usize) -> (NmpcExpert, State, f64) {
        let mut e = NmpcExpert::new(settings).expect("valid");
        e.set_waypoints(&[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]])
            .expect("path");
        let model = LagModel::new(settings.model.clone());
        let mut x = start;
        let mut max_lateral_late: f64 = 0.0;
        for i in 0..steps {
            let o = e.step(&RobotState::from_array(&x), i as u64 * DT_NS);
            assert!(!o.status.is_braking(), "step {i}: {}", o.status);
            assert!(o.v_m_s.is_finite() && o.omega_rad_s.is_finite());
            x = model.step(&x, &[o.v_m_s, o.omega_rad_s], settings.dt_s, 4);
            if (15..25).contains(&i) {
                max_lateral_late = max_lateral_late.max(x[1].abs());
            }
        }
        (e, x, max_lateral_late)
    }

    #[test]
    fn rti_converges_onto_the_path_and_turns_the_corner() {
        let s = NmpcSettings::default();
        let (_, x, lateral) = follow(&s, [0.0, 0.4, 0.5, 0.0, 0.0], 40);
        assert!(lateral < 0.05, "still {lateral} m off the first leg");
        // 40 steps × 0.2 s × 0.6 m/s = 4.8 m: past the corner, on the second leg.
        assert!((x[0] - 4.0).abs() < 0.1 && x[1] > 0.3, "at {x:?}");
    }

    /// A planner republishing its route once a second restarted the solver each time, and the
    /// robot fell into a limit cycle (v to 0 every second): an unchanged route now changes
    /// nothing, and a changed one keeps the warm start.
    #[test]
    fn a_republished_route_changes_no_command() {
        let s = NmpcSettings::default();
        let route = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]];
        let (mut once, mut again) = (
            NmpcExpert::new(&s).expect("valid"),
            NmpcExpert::new(&s).expect("valid"),
        );
        assert_eq!(once.set_waypoints(&route), Ok(RouteUpdate::Replaced));
        assert_eq!(again.set_waypoints(&route), Ok(RouteUpdate::Replaced));
        let model = LagModel::new(s.model.clone());
        let mut x: State = [0.0, 0.1, 0.2, 0.0, 0.0];
        for k in 0..25u64 {
            if k % 5 == 4 {
                assert_eq!(again.set_waypoints(&route), Ok(RouteUpdate::Unchanged));
            }
            let state = RobotState::from_array(&x);
            let (a, b) = (once.step(&state, k * DT_NS), again.step(&state, k * DT_NS));
            assert_eq!(
                (a.v_m_s.to_bits(), a.omega_rad_s.to_bits()),
                (b.v_m_s.to_bits(), b.omega_rad_s.to_bits()),
                "step {k}"
            );
            x = model.step(&x, &[a.v_m_s, a.omega_rad_s], s.dt_s, 4);
        }
        assert!(x[0] > 1.0, "it drove along the route: {x:?}");
        // A changed route keeps the last solution as the next step's warm start.
        let moved = [[0.0, 0.0], [3.0, 0.5], [3.0, 3.0]];
        assert_eq!(again.set_waypoints(&moved), Ok(RouteUpdate::Replaced));
        assert!(again.prediction().is_some(), "the warm start survives");
        let o = again.step(&RobotState::from_array(&x), 25 * DT_NS);
        assert!(matches!(o.status, NmpcStatus::Solved(_)), "{}", o.status);
    }

    #[test]
    fn converge_mode_reaches_a_fixed_point() {
        let s = NmpcSettings {
            mode: SqpMode::Converge,
            ..NmpcSettings::default()
        };
        let mut e = NmpcExpert::new(&s).expect("valid");
        e.set_waypoints(&[[0.0, 0.0], [5.0, 1.0]]).expect("path");
        let o = e.step(
            &RobotState {
                x_m: 0.2,
                y_m: -0.5,
                theta_rad: 1.0,
                ..RobotState::default()
            },
            0,
        );
        let NmpcStatus::Solved(out) = o.status else {
            panic!("{}", o.status)
        };
        assert!(out.converged && out.sqp_iterations > 1, "{out:?}");
        // One more iteration from the converged point does not lower the cost.
        let traj = e.prediction().expect("solution").clone();
        let j = ocp_cost(&s, &[0.0, 0.0], e.reference_window(), &traj);
        let mut ocp = Ocp::new(&s).expect("qp");
        let mut again = traj.clone();
        let window = e.reference_window().to_vec();
        let r = ocp.solve(&traj.x[0], &[0.0, 0.0], &window, &mut again, 1, 0.0);
        assert!(r.failure.is_none());
        let j2 = ocp_cost(&s, &[0.0, 0.0], &window, &again);
        assert!((j - j2).abs() <= 1e-6 * j, "{j} vs {j2}");
    }

    #[test]
    fn brakes_within_rate_limits_without_nan() {
        let s = NmpcSettings::default();
        let (mut e, x, _) = follow(&s, [0.0, 0.0, 0.0, 0.0, 0.0], 10);
        let o = e.step(
            &RobotState {
                x_m: f64::NAN,
                ..RobotState::from_array(&x)
            },
            10 * DT_NS,
        );
        assert_eq!(o.status, NmpcStatus::Braking(BrakeReason::NonFiniteState));
        assert!(o.v_m_s >= 0.0 && o.v_m_s.is_finite());
        let mut v = o.v_m_s;
        for i in 0..5 {
            let o = e.step(
                &RobotState {
                    theta_rad: f64::INFINITY,
                    ..RobotState::default()
                },
                (11 + i) * DT_NS,
            );
            assert!(v - o.v_m_s <= s.dv_max_m_s() + 1e-12);
            v = o.v_m_s;
        }
        assert_eq!(v, 0.0);
        let mut fresh = NmpcExpert::new(&s).expect("valid");
        let o = fresh.step(&RobotState::default(), 0);
        assert_eq!(o.status, NmpcStatus::Braking(BrakeReason::NoReference));
        assert_eq!((o.v_m_s, o.omega_rad_s), (0.0, 0.0));
    }

    #[test]
    fn solver_time_limit_is_a_braking_status() {
        let s = NmpcSettings {
            qp_time_limit_s: 1e-9,
            ..NmpcSettings::default()
        };
        let mut e = NmpcExpert::new(&s).expect("valid");
        e.set_waypoints(&[[0.0, 0.0], [5.0, 0.0]]).expect("path");
        let o = e.step(&RobotState::default(), 0);
        assert_eq!(
            o.status,
            NmpcStatus::Braking(BrakeReason::Solver(QpFailure::MaxTime))
        );
        assert_eq!((o.v_m_s, o.omega_rad_s), (0.0, 0.0));
    }

    #[test]
    fn under_a_delay_the_first_intervals_run_the_commands_already_sent() {
        // 0.3 s at dt 0.2 s: interval k runs u_{k−2} for 0.1 s, then u_{k−1}.
        let s = NmpcSettings {
            model: crate::expert::LagModelParams {
                delay_s: 0.3,
                ..crate::expert::LagModelParams::default()
            },
            qp_time_limit_s: 10.0,
            ..NmpcSettings::default()
        };
        let mut ocp = Ocp::new(&s).expect("qp");
        assert_eq!(ocp.delay_steps(), 1);
        let path = ReferencePath::from_waypoints(
            &[[0.0, 0.0], [3.0, 1.0]],
            s.reference_spacing_m(),
            s.v_ref_m_s,
        )
        .expect("path");
        let mut window = Vec::new();
        path.window(0, s.horizon + 1, 0.0, &mut window);
        let x0 = [0.0, 0.1, 0.0, 0.3, 0.0];
        let past = [[0.4, 0.2], [0.3, -0.1]];
        let mut traj = Trajectory::from_reference(&x0, &window);
        let out = ocp.solve_delayed(&x0, &past, &window, &mut traj, 50, 1e-9);
        assert!(out.failure.is_none() && out.converged, "{out:?}");
        let m = LagModel::new(s.model.clone());
        let (x1, _) = m.interval(&x0, &past[0], &past[1], 0.1, s.dt_s, 2);
        let (x2, _) = m.interval(&x1, &traj.u[0], &past[0], 0.1, s.dt_s, 2);
        for (got, want) in [(traj.x[1], x1), (traj.x[2], x2)] {
            assert!(
                got.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6),
                "{got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn stops_at_the_goal() {
        let s = NmpcSettings::default();
        let mut e = NmpcExpert::new(&s).expect("valid");
        e.set_waypoints(&[[0.0, 0.0], [1.0, 0.0]]).expect("path");
        let model = LagModel::new(s.model.clone());
        let mut x = [0.0; 5];
        let mut last = None;
        for i in 0..60u64 {
            let o = e.step(&RobotState::from_array(&x), i * DT_NS);
            x = model.step(&x, &[o.v_m_s, o.omega_rad_s], s.dt_s, 4);
            last = Some(o);
        }
        let o = last.expect("stepped");
        assert_eq!(o.status, NmpcStatus::Braking(BrakeReason::GoalReached));
        assert!(
            (x[0] - 1.0).abs() < s.goal_tolerance_m && x[3].abs() < 0.01,
            "{x:?}"
        );
    }
}
