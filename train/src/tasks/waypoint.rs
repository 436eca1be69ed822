//! The waypoint task, eq. (4): R = w_g r^g + w_t r^t. Spawn at a random pose; a waypoint
//! 1–2.5 m ahead (legs turn by ±0.8 rad, as `phantom sim`'s routes); r^g on reaching one
//! (within the episode's tolerance, [`WAYPOINT_TOLERANCE_M`] by default) and the next is spawned; r^t when one is not reached within
//! [`WAYPOINT_DEADLINE_S`] (fail). Success: [`WAYPOINT_EPISODE_S`] without missing one.
//! Observation: the current waypoint in the robot frame, `Route::observation` (what the
//! waypoint node feeds).
use phantom_core::route::{Pose2 as RoutePose, Route};
use phantom_core::twin::TwinState;
use phantom_core::world::Pose2;
use phantom_policy::ObservationBuilder;
use rand::RngExt;
use rand_pcg::Pcg64;

use super::rewards::{RewardTerm, RewardTerms, RewardWeights};
use super::rules::{Ending, Scene, StepFacts, TaskRules};
use super::settings::draw;
use super::{route_pose, CONTROL_DT_S};

/// Waypoint reached within this, m, by default (the randomization's `waypoint_tolerance_m`
/// draws it per episode).
pub const WAYPOINT_TOLERANCE_M: f64 = 0.3;
/// Time to reach one waypoint, s.
pub const WAYPOINT_DEADLINE_S: f64 = 8.0;
/// Waypoint episode length (success when reached), s.
pub const WAYPOINT_EPISODE_S: f64 = 20.0;

/// The waypoint task's episode.
#[derive(Debug, Default)]
pub struct WaypointRules {
    route: Route,
    since_waypoint_s: f64,
}

impl TaskRules for WaypointRules {
    fn spawn(&mut self, scene: Scene<'_>, rng: &mut Pcg64) {
        self.since_waypoint_s = 0.0;
        let th = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let start = TwinState {
            x_m: rng.random_range(-0.5..0.5),
            y_m: rng.random_range(-0.5..0.5),
            theta_rad: th,
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        };
        scene.twin.set_state(start);
        let mut heading = th + rng.random_range(-0.3..0.3);
        let mut p = [start.x_m, start.y_m];
        let n = (WAYPOINT_EPISODE_S / 0.8) as usize + 2;
        let wps = (0..n)
            .map(|_| {
                let d = rng.random_range(1.0..2.5);
                p = [p[0] + d * heading.cos(), p[1] + d * heading.sin()];
                heading += rng.random_range(-0.8..0.8);
                p
            })
            .collect();
        // Drawn last, so the default (one value, no draw) leaves the episode's other draws.
        let tolerance = draw(rng, scene.settings.randomization.waypoint_tolerance_m);
        self.route = Route::new(wps, tolerance);
    }

    fn observe(&self, pose: Pose2, obs: &mut ObservationBuilder) {
        let o = self
            .route
            .observation(&route_pose(pose))
            .unwrap_or([0.0; 2]);
        obs.set_waypoint(o);
    }

    fn judge(&mut self, step: &StepFacts, w: &RewardWeights, out: &mut RewardTerms) -> Ending {
        self.since_waypoint_s += CONTROL_DT_S;
        let before = self.route.next_index();
        self.route.update(&RoutePose {
            x_m: step.pose.x_m,
            y_m: step.pose.y_m,
            yaw_rad: step.pose.theta_rad,
        });
        let reached = self.route.next_index() - before;
        if reached > 0 {
            out.earn(w, RewardTerm::WaypointReached, reached as f32);
            self.since_waypoint_s = 0.0;
        }
        if self.since_waypoint_s > WAYPOINT_DEADLINE_S {
            out.earn(w, RewardTerm::WaypointMissed, 1.0);
            Ending::TimeOut
        } else if step.t_s >= WAYPOINT_EPISODE_S - 1e-9 {
            Ending::Success
        } else {
            Ending::Running
        }
    }

    fn time_left(&self, _t_s: f64) -> f64 {
        1.0 - self.since_waypoint_s / WAYPOINT_DEADLINE_S
    }
}
