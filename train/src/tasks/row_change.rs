//! The row-change task, eq. (6): R = w_a r^a + w_g r^g + w_c r^c. The maneuver starts
//! [`ROW_CHANGE_START_M`] before a corridor's end; the goal is a disk inside the neighbour
//! corridor on the left (`Field::next_row_goal`); a collision or the time limit ends it. A
//! time-out is weighed as a collision (see `RewardWeights::time_out`). r^a is the dense
//! penalty on reversing (0 by default).
//!
//! Spawn range (the thesis' "range of agent's spawning position"): with probability
//! [`SpawnWindow::along_path`] the episode starts at a uniformly drawn point of the nominal
//! maneuver ([`row_change_path`]: out of the row, a half circle over the headland, into the
//! neighbour) instead of at its start. Training uses it (a full 180° turn is never found by
//! per-step exploration noise, so without it no episode ever reaches the goal); `phantom eval`
//! runs the full maneuver only (0).
//!
//! Observation: the grid and the next waypoint of the route the `row_change` node builds from
//! the pose where the maneuver starts.
use phantom_core::expert::{RowChange, RowChangeSettings};
use phantom_core::row_change_route::{RowChangeRoute, RowChangeRouteSettings};
use phantom_core::world::row_change_path::{
    ROW_CHANGE_EXIT_M, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M, ROW_CHANGE_START_M,
};
use phantom_core::world::{row_change_path, Field, GoalRegion, Pose2, RowChangePath};
use phantom_core::SettingsError;
use phantom_policy::ObservationBuilder;
use rand::RngExt;
use rand_pcg::Pcg64;

use super::rewards::{RewardTerm, RewardTerms, RewardWeights};
use super::rules::{Ending, Scene, SpawnWindow, StepFacts, TaskRules};
use super::{grid_task_ending, place_near, random_field, route_pose, CONTROL_DT_S};

/// Row change: an episode ends (as a time-out) when the robot is this far from its route, m.
pub const ROW_CHANGE_STRAY_M: f64 = 1.0;
/// Row change: time limit of the full maneuver, s (an episode spawned at progress u along
/// the maneuver gets this × (1 − u/2)).
pub const ROW_CHANGE_TIME_LIMIT_S: f64 = 25.0;

/// The row-change task's episode.
#[derive(Debug)]
pub struct RowChangeRules {
    goal: GoalRegion,
    time_limit_s: f64,
    /// The route the `row_change` node would build (observation `waypoint[2]`).
    route: RowChangeRoute,
}

impl Default for RowChangeRules {
    fn default() -> Self {
        Self {
            goal: GoalRegion::default(),
            time_limit_s: 0.0,
            route: RowChangeRoute::from_start(
                &route_pose(Pose2::default()),
                &RowChangeRouteSettings::default(),
            ),
        }
    }
}

impl TaskRules for RowChangeRules {
    fn spawn(&mut self, scene: Scene<'_>, rng: &mut Pcg64) {
        let (field, k) = random_field(scene.settings, rng);
        let path = row_change_path(&field, k);
        let SpawnWindow {
            along_path,
            progress_min,
            progress_max,
        } = *scene.spawn;
        let u: f64 = if rng.random_range(0.0..1.0) < along_path {
            let lo = progress_min.clamp(0.0, 0.99);
            rng.random_range(lo..progress_max.clamp(lo + 0.01, 1.0))
        } else {
            0.0
        };
        self.goal = field
            .next_row_goal(k, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
            .expect("k + 1 is a corridor");
        // The time limit shrinks with the part of the maneuver left, to half of it at the
        // goal. At 30 %, a spawn at progress 0.6 had 10 s for 1.9 m, and a privileged path
        // follower at the experts' turn speed (0.25 m/s) timed out in 18 % of them
        // (`--example row_change_feasibility`), a ceiling the curriculum could not pass.
        self.time_limit_s = ROW_CHANGE_TIME_LIMIT_S * (1.0 - 0.5 * u);
        let full_row_change = u == 0.0;
        // A full row change starts where the under-canopy policy hands over, on the row's
        // centre line and aligned with it (±5 cm, ±0.05 rad): its route is built from that
        // pose, and a start turned by 0.15 rad would swing the half circle 0.25 m sideways, as
        // far as the row end. A spawn along the path keeps the wider spread, so the policy
        // learns to correct its pose.
        let (lat_max, yaw_max) = if full_row_change {
            (0.05, 0.05)
        } else {
            (0.08, 0.15)
        };
        let pose = place_near(scene.twin, path.at(u), lat_max, yaw_max, rng);
        self.route = randomized_row_change_route(
            &path,
            pose,
            full_row_change,
            field.settings().row_spacing_m,
            rng,
        );
        // A spawn along the path starts with the waypoints behind it passed.
        self.route.update(&route_pose(pose));
        *scene.field = Some(field);
    }

    fn observe(&self, pose: Pose2, obs: &mut ObservationBuilder) {
        obs.set_waypoint(self.route.observation(&route_pose(pose)));
    }

    fn judge(&mut self, step: &StepFacts, w: &RewardWeights, out: &mut RewardTerms) -> Ending {
        let before = self.route.next_index();
        self.route.update(&route_pose(step.pose));
        let reached = self.route.next_index() - before;
        if step.proposed[0] < 0.0 {
            out.earn(w, RewardTerm::Reversing, 1.0);
        }
        out.earn(w, RewardTerm::RouteWaypoint, reached as f32);
        // Straying ends the episode as the time-out it would come to: with the time-out 25 s
        // away, and discounted by γ^250 ≈ 0.08, driving out of the field into open ground was
        // the policy's way to avoid the early −1 of a collision (measured: 85 % time-outs, the
        // greedy policy driving straight out of the headland).
        let strayed = self.route.distance_m([step.pose.x_m, step.pose.y_m]) > ROW_CHANGE_STRAY_M;
        grid_task_ending(
            step,
            &self.goal,
            step.t_s >= self.time_limit_s || strayed,
            w,
            out,
        )
    }

    fn time_left(&self, t_s: f64) -> f64 {
        1.0 - t_s / self.time_limit_s.max(CONTROL_DT_S)
    }

    fn goal(&self) -> Option<[f64; 2]> {
        Some([self.goal.x_m, self.goal.y_m])
    }

    fn row_change_route(&self) -> Option<&RowChangeRoute> {
        Some(&self.route)
    }
}

/// The row-change expert set up for this task's maneuver in `field` (the nominal
/// [`row_change_path`]: its exit leg from the spawn, [`ROW_CHANGE_START_M`] before the row
/// end, and its entry leg up to the goal).
pub fn row_change_expert(field: &Field) -> Result<RowChange, SettingsError> {
    RowChange::new(RowChangeSettings {
        row_spacing_m: field.settings().row_spacing_m,
        exit_distance_m: ROW_CHANGE_START_M + ROW_CHANGE_EXIT_M,
        enter_distance_m: ROW_CHANGE_EXIT_M + ROW_CHANGE_GOAL_INSIDE_M,
        ..RowChangeSettings::default()
    })
}

/// The route of one row-change episode, as the `row_change` node would build it: from the
/// odometry pose where the maneuver starts, with the errors the field adds. For a full
/// maneuver the start is the spawn itself; for a spawn along the path it is the nominal start
/// with a full maneuver's placement noise (±5 cm, ±0.05 rad). On top: a start up to ±0.15 m
/// early or late along the row and a `row_spacing_m` parameter off by up to ±0.03 m.
fn randomized_row_change_route(
    path: &RowChangePath,
    spawn: Pose2,
    full_row_change: bool,
    row_spacing_m: f64,
    rng: &mut Pcg64,
) -> RowChangeRoute {
    let nominal = path.at(0.0);
    let start = if full_row_change {
        spawn
    } else {
        let (sin, cos) = nominal.theta_rad.sin_cos();
        let lat = rng.random_range(-0.05..0.05);
        Pose2 {
            x_m: nominal.x_m - sin * lat,
            y_m: nominal.y_m + cos * lat,
            theta_rad: nominal.theta_rad + rng.random_range(-0.05..0.05),
        }
    };
    let settings = RowChangeRouteSettings {
        row_spacing_m: row_spacing_m + rng.random_range(-0.03..0.03),
        row_end_ahead_m: ROW_CHANGE_START_M + rng.random_range(-0.15..0.15),
        exit_past_end_m: ROW_CHANGE_EXIT_M,
        goal_inside_m: ROW_CHANGE_GOAL_INSIDE_M,
        ..RowChangeRouteSettings::default()
    };
    RowChangeRoute::from_start(&route_pose(start), &settings)
}
