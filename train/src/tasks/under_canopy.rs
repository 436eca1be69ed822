//! The under-canopy task, eq. (5): R = w_g r^g + w_c r^c + w_t r^t. A randomized field (row
//! spacing, curvature, row pose, stem jitter and gaps, obstacle diameter), spawn at a corridor
//! entry with random lateral offset and heading, goal a disk past the row end; a collision of
//! the footprint or the time limit ends it. Observation: the grid alone (the world's 2D
//! multi-channel LiDAR emulation through the node's `GridBuilder`).
use phantom_core::world::GoalRegion;
use rand_pcg::Pcg64;

use super::rewards::{RewardTerms, RewardWeights};
use super::rules::{Ending, Scene, StepFacts, TaskRules};
use super::{grid_task_ending, place_near, random_field, CONTROL_DT_S};

/// Average speed the time limit allows down the row, m/s.
const ROW_SPEED_M_S: f64 = 0.3;

/// The under-canopy task's episode.
#[derive(Debug, Default)]
pub struct UnderCanopyRules {
    goal: GoalRegion,
    time_limit_s: f64,
}

impl TaskRules for UnderCanopyRules {
    fn spawn(&mut self, scene: Scene<'_>, rng: &mut Pcg64) {
        let (field, k) = random_field(scene.settings, rng);
        let entry = field.corridor_entry(k, 0.5);
        self.goal = field.end_of_row_goal(k, 0.5, 0.4);
        self.time_limit_s = (scene.settings.row_length_m + 1.0) / ROW_SPEED_M_S;
        let dr = &scene.settings.randomization;
        place_near(
            scene.twin,
            entry,
            dr.spawn_lateral_m,
            dr.spawn_heading_rad,
            rng,
        );
        *scene.field = Some(field);
    }

    fn judge(&mut self, step: &StepFacts, w: &RewardWeights, out: &mut RewardTerms) -> Ending {
        grid_task_ending(step, &self.goal, step.t_s >= self.time_limit_s, w, out)
    }

    fn time_left(&self, t_s: f64) -> f64 {
        1.0 - t_s / self.time_limit_s.max(CONTROL_DT_S)
    }

    fn goal(&self) -> Option<[f64; 2]> {
        Some([self.goal.x_m, self.goal.y_m])
    }
}
