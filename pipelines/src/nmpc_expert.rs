//! Odometry + waypoints → NMPC ([`phantom_core::expert::NmpcExpert`]) → safety: the
//! `nmpc_expert` node's step, which its replay runs too.
//!
//! The NMPC solves from the latest odometry (pose and body velocities) at each tick; a
//! nav_msgs/Path replaces its waypoints, unless it is the route being followed, republished
//! (planners do, once a second or faster): that changes nothing, so the solver keeps its warm
//! start and its command history. A failed solve brakes and is counted. The safety filter
//! then bounds the command and zeroes it on stale inputs, as in every node.
use phantom_core::expert::{
    BrakeReason, NmpcError, NmpcExpert, NmpcSettings, NmpcStatus, ReferenceError, RobotState,
};
use phantom_core::route::RouteUpdate;
use phantom_core::safety::{SafetyFilter, SafetyInput, SafetySettings, VelocityCommand};
use phantom_core::SettingsError;
use phantom_msgs::{Imu, Odometry, Path};

use super::grid_policy::{Cycle, InputSeen, InputsSeen, PipelineError, RoutesTaken};
use super::status::CycleStatus;
use super::{NodeInput, NodePipeline, NodeTick};

/// Why the pipeline could not be made.
#[derive(Debug, thiserror::Error)]
pub enum NmpcPipelineError {
    /// The NMPC configuration.
    #[error(transparent)]
    Nmpc(#[from] NmpcError),
    /// The safety settings.
    #[error(transparent)]
    Safety(#[from] SettingsError),
}

/// One control tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct NmpcCycle {
    /// The command (after safety), the safety verdict and the odometry, IMU and routes the
    /// tick rested on (no policy, no grid).
    pub tick: Cycle,
    /// The solver's outcome (`None`: no odometry yet, the command is zero).
    pub solver: Option<NmpcStatus>,
    /// Solves failed (or refused a non-finite state) since the pipeline was made.
    pub solve_failures: u64,
}

impl NmpcCycle {
    /// Whether this tick's solve failed (the NMPC braked for its solver or its state).
    pub fn solve_failed(&self) -> bool {
        matches!(
            self.solver,
            Some(NmpcStatus::Braking(
                BrakeReason::Solver(_) | BrakeReason::NonFiniteState
            ))
        )
    }

    /// The status the node publishes for this tick at `t_ns`.
    pub fn status_at(&self, t_ns: u64, compute_ms: Option<f64>) -> CycleStatus {
        CycleStatus {
            solver: self.solver.map(|s| s.to_string()),
            solve_failures: Some(self.solve_failures),
            ..CycleStatus::of(&self.tick, t_ns, compute_ms)
        }
    }
}

/// The robot state odometry reports (odom → base_link pose, body twist).
pub fn robot_state(o: &Odometry) -> RobotState {
    RobotState {
        x_m: o.pose.pose.position.x,
        y_m: o.pose.pose.position.y,
        theta_rad: o.pose.pose.orientation.yaw(),
        v_m_s: o.twist.twist.linear.x,
        omega_rad_s: o.twist.twist.angular.z,
    }
}

/// The pipeline state.
#[derive(Debug)]
pub struct NmpcExpertPipeline {
    expert: NmpcExpert,
    safety: SafetyFilter,
    /// The latest odometry's state (a non-finite one makes the NMPC brake).
    state: Option<RobotState>,
    solve_failures: u64,
    inputs: InputsSeen,
}

impl NmpcExpertPipeline {
    /// The NMPC of `settings` behind a safety filter of `safety`, with no waypoints yet.
    pub fn new(settings: &NmpcSettings, safety: SafetySettings) -> Result<Self, NmpcPipelineError> {
        Ok(Self {
            expert: NmpcExpert::new(settings)?,
            safety: SafetyFilter::new(safety)?,
            state: None,
            solve_failures: 0,
            inputs: InputsSeen {
                routes: Some(RoutesTaken::default()),
                ..InputsSeen::default()
            },
        })
    }

    /// The NMPC's settings.
    pub fn settings(&self) -> &NmpcSettings {
        self.expert.settings()
    }

    /// The control rate, Hz (one tick per NMPC step `dt_s`).
    pub fn control_rate_hz(&self) -> f32 {
        (1.0 / self.expert.settings().dt_s) as f32
    }

    /// Changes the safety limits while running.
    pub fn set_safety(&mut self, settings: SafetySettings) -> Result<(), SettingsError> {
        self.safety.set_settings(settings)
    }

    /// The safety filter (input ages for diagnostics).
    pub fn safety(&self) -> &SafetyFilter {
        &self.safety
    }

    /// Odometry arrived at `recv_ns`: the state the next solve starts from.
    pub fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        self.state = Some(robot_state(odom));
        let stamp_ns = phantom_core::time::ns_from_time(&odom.header.stamp);
        self.inputs.odom = Some(InputSeen { stamp_ns, recv_ns });
        self.safety.note_input(SafetyInput::Odom, recv_ns);
    }

    /// An IMU sample arrived at `recv_ns` (its age, for a safety filter that requires it).
    pub fn on_imu(&mut self, imu: &Imu, recv_ns: u64) {
        let stamp_ns = phantom_core::time::ns_from_time(&imu.header.stamp);
        self.inputs.imu = Some(InputSeen { stamp_ns, recv_ns });
        self.safety.note_input(SafetyInput::Imu, recv_ns);
    }

    /// The waypoints (`[x, y]` in `odom`) to follow: the configured ones at start. The route
    /// being followed, given again, changes nothing ([`RouteUpdate::Unchanged`]).
    pub fn set_waypoints(&mut self, points: &[[f64; 2]]) -> Result<RouteUpdate, ReferenceError> {
        self.expert.set_waypoints(points)
    }

    /// A route message (`/phantom/waypoints`): its poses' positions as the waypoints.
    pub fn set_path(&mut self, path: &Path) -> Result<RouteUpdate, ReferenceError> {
        if let Some(r) = &mut self.inputs.routes {
            r.paths += 1;
        }
        self.set_waypoints(&path_points(path))
    }

    /// Sets the inputs' receive times to what a recorded tick says the live node had
    /// (replay: the recorder received them at other times).
    pub fn restore_receive_times(&mut self, seen: &InputsSeen) {
        let mine = [
            (SafetyInput::Odom, seen.odom, &mut self.inputs.odom),
            (SafetyInput::Imu, seen.imu, &mut self.inputs.imu),
        ];
        for (input, live, mine) in mine {
            if let (Some(live), Some(mine)) = (live, mine) {
                self.safety.restore_input(input, live.recv_ns);
                mine.recv_ns = live.recv_ns;
            }
        }
    }

    /// One control tick at `now_ns`: solve from the latest odometry (zero before any), then
    /// the safety filter.
    pub fn tick(&mut self, now_ns: u64) -> NmpcCycle {
        let (proposed, solver) = match &self.state {
            Some(s) => {
                let out = self.expert.step(s, now_ns);
                (
                    VelocityCommand::new(out.v_m_s, out.omega_rad_s),
                    Some(out.status),
                )
            }
            None => (VelocityCommand::ZERO, None),
        };
        let (cmd, status) = self.safety.filter(proposed, now_ns);
        let mut cycle = NmpcCycle {
            tick: Cycle {
                cmd,
                status,
                policy: None,
                grid_stamp_ns: None,
                grid_imu_stamp_ns: None,
                inputs: self.inputs,
            },
            solver,
            solve_failures: self.solve_failures,
        };
        if cycle.solve_failed() {
            self.solve_failures += 1;
            cycle.solve_failures = self.solve_failures;
        }
        cycle
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.safety.stop()
    }
}

/// The positions of a route's poses.
pub fn path_points(path: &Path) -> Vec<[f64; 2]> {
    path.poses
        .iter()
        .map(|q| [q.pose.position.x, q.pose.position.y])
        .collect()
}

impl NodePipeline for NmpcExpertPipeline {
    const INPUTS: &'static [NodeInput] = &[NodeInput::Odom, NodeInput::Imu, NodeInput::Path];
    fn needs(&self) -> &'static [NodeInput] {
        &[NodeInput::Odom]
    }
    fn on_imu(&mut self, imu: &Imu, recv_ns: u64) -> Result<(), PipelineError> {
        Self::on_imu(self, imu, recv_ns);
        Ok(())
    }
    fn on_odom(&mut self, odom: &Odometry, recv_ns: u64) {
        Self::on_odom(self, odom, recv_ns);
    }
    fn on_path(&mut self, path: &Path, _recv_ns: u64) -> Result<(), PipelineError> {
        self.set_path(path).map(|_| ()).map_err(Into::into)
    }
    fn restore_receive_times(&mut self, seen: &InputsSeen) {
        Self::restore_receive_times(self, seen);
    }
    fn control_rate_hz(&self) -> f32 {
        Self::control_rate_hz(self)
    }
    fn latent(&self) -> &[f32] {
        &[]
    }
    fn safety(&self) -> &SafetyFilter {
        Self::safety(self)
    }
    fn stop(&mut self) -> VelocityCommand {
        Self::stop(self)
    }
    fn node_tick(&mut self, now_ns: u64) -> NodeTick {
        let cycle = self.tick(now_ns);
        NodeTick {
            status: cycle.status_at(now_ns, None),
            cycle: cycle.tick,
            error: None,
            events: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_msgs::odom;

    const T0: u64 = 1_700_000_000_000_000_000;
    const DT_NS: u64 = 200_000_000;

    fn route(points: &[[f64; 2]]) -> Path {
        crate::test_msgs::route("odom", points)
    }

    fn pipeline() -> NmpcExpertPipeline {
        let safety = SafetySettings {
            required_inputs: vec![SafetyInput::Odom],
            ..SafetySettings::default()
        };
        NmpcExpertPipeline::new(&NmpcSettings::default(), safety).expect("pipeline")
    }

    /// Drives a unicycle for `ticks` NMPC steps along `waypoints`, the route given again every
    /// `republish` ticks (never with 0); the commands, bit for bit.
    fn drive(waypoints: &[[f64; 2]], ticks: usize, republish: usize) -> Vec<[u64; 2]> {
        let mut p = pipeline();
        let path = route(waypoints);
        assert_eq!(p.set_path(&path).expect("route"), RouteUpdate::Replaced);
        let mut x = RobotState::default();
        let mut cmds = Vec::new();
        for k in 0..ticks {
            let t = T0 + k as u64 * DT_NS;
            if republish > 0 && k > 0 && k % republish == 0 {
                assert_eq!(p.set_path(&path).expect("route"), RouteUpdate::Unchanged);
            }
            p.on_odom(&odom(&x, t), t);
            let c = p.tick(t + 1_000_000);
            assert!(!c.solve_failed(), "tick {k}: {:?}", c.solver);
            let dt = DT_NS as f64 * 1e-9;
            x.x_m += c.tick.cmd.v_m_s * x.theta_rad.cos() * dt;
            x.y_m += c.tick.cmd.v_m_s * x.theta_rad.sin() * dt;
            x.theta_rad += c.tick.cmd.omega_rad_s * dt;
            (x.v_m_s, x.omega_rad_s) = (c.tick.cmd.v_m_s, c.tick.cmd.omega_rad_s);
            cmds.push([c.tick.cmd.v_m_s.to_bits(), c.tick.cmd.omega_rad_s.to_bits()]);
        }
        cmds
    }

    /// Issue #25 item 5: a planner republishing its unchanged route once a second reset the
    /// solver each time (a 1 s limit cycle). An unchanged route changes nothing: the commands
    /// are those of the route sent once, bit for bit.
    #[test]
    fn a_route_republished_unchanged_keeps_the_solver_state() {
        let wps = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]];
        let once = drive(&wps, 25, 0);
        assert_eq!(drive(&wps, 25, 5), once);
        assert!(
            once.iter().any(|c| f64::from_bits(c[0]) > 0.1),
            "never drove"
        );
        // A changed route is taken (and drives otherwise).
        let mut p = pipeline();
        p.set_path(&route(&wps)).expect("route");
        let other = route(&[[0.0, 0.0], [0.0, 3.0]]);
        assert_eq!(p.set_path(&other).expect("route"), RouteUpdate::Replaced);
        assert_eq!(p.inputs.routes, Some(RoutesTaken { paths: 2, goals: 0 }));
    }

    #[test]
    fn the_status_says_the_solver_and_the_inputs_and_reads_back() {
        let mut p = pipeline();
        let c = p.tick(T0);
        assert_eq!((c.solver, c.tick.cmd), (None, VelocityCommand::ZERO));
        p.set_path(&route(&[[0.0, 0.0], [2.0, 0.0]]))
            .expect("route");
        p.on_odom(&odom(&RobotState::default(), T0), T0 + 5);
        let c = p.tick(T0 + DT_NS);
        let status = c.status_at(T0 + DT_NS, None);
        assert!(status
            .solver
            .as_deref()
            .is_some_and(|s| s.starts_with("solved")));
        assert_eq!(status.solve_failures, Some(0));
        let inputs = status.inputs.expect("inputs");
        assert_eq!(
            inputs.odom.map(|o| (o.stamp_ns, o.recv_ns)),
            Some((Some(T0), T0 + 5))
        );
        assert_eq!(inputs.routes, Some(RoutesTaken { paths: 1, goals: 0 }));
        assert_eq!(CycleStatus::parse(&status.to_json()), Some(status));
    }

    #[test]
    fn a_replay_ages_odometry_by_the_live_receive_time() {
        // Live, the odometry arrived at T0 and the tick 0.25 s later found it stale (0.2 s
        // timeout); the recorder got it 0.1 s later, which alone would not be stale.
        let mut live = pipeline();
        live.on_odom(&odom(&RobotState::default(), T0), T0);
        let t = T0 + 250_000_000;
        let live_cycle = live.tick(t);
        assert!(live_cycle.tick.status.is_zeroed());
        let mut replay = pipeline();
        replay.on_odom(&odom(&RobotState::default(), T0), T0 + 100_000_000);
        replay.restore_receive_times(&live_cycle.tick.inputs);
        assert_eq!(replay.tick(t), live_cycle);
    }
}
