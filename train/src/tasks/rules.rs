//! What makes a task: its spawn, its part of the observation, its reward terms and when its
//! episode ends. [`super::Env`] owns the world every task shares (the twin, the field, the
//! LiDAR and grid, the nodes' command path) and asks its task's rules at each of these points.
use phantom_core::row_change_route::RowChangeRoute;
use phantom_core::world::{Field, Pose2};
use phantom_policy::ObservationBuilder;
use rand_pcg::Pcg64;

use super::randomized_twin::RandomizedTwin;
use super::rewards::{RewardTerms, RewardWeights};
use super::settings::TaskSettings;

/// Row change: where along the nominal maneuver episodes may start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpawnWindow {
    /// Probability that an episode starts at a uniformly drawn point of the nominal maneuver
    /// instead of its start (0 = always the full maneuver, as `phantom eval`).
    pub along_path: f64,
    /// The earliest progress a spawn along the path may start at (the reverse curriculum of
    /// `phantom train stage2 --spawn-curriculum` lowers it from near the goal to 0).
    pub progress_min: f64,
    /// The latest (1 = up to the neighbour's mouth; the curriculum's window keeps spawns near
    /// its frontier).
    pub progress_max: f64,
}

impl Default for SpawnWindow {
    fn default() -> Self {
        Self {
            along_path: 0.0,
            progress_min: 0.0,
            progress_max: 1.0,
        }
    }
}

/// What a task's spawn may set up.
#[derive(Debug)]
pub struct Scene<'a> {
    /// The episode's twin (already randomized); the spawn sets its state.
    pub twin: &'a mut RandomizedTwin,
    /// The episode's field (grid tasks set it; the waypoint task leaves it empty).
    pub field: &'a mut Option<Field>,
    /// The task settings.
    pub settings: &'a TaskSettings,
    /// Row change: the spawn window.
    pub spawn: &'a SpawnWindow,
}

/// What one control step did, for the task to judge.
#[derive(Debug, Clone, Copy)]
pub struct StepFacts {
    /// The robot's pose after the step.
    pub pose: Pose2,
    /// Episode time after the step, s.
    pub t_s: f64,
    /// The footprint touched a stem or obstacle during the step.
    pub collided: bool,
    /// The policy's proposal (v, ω), before the safety filter.
    pub proposed: [f32; 2],
}

/// How a step left the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Not over.
    Running,
    /// Over, succeeded.
    Success,
    /// Over by a collision.
    Collision,
    /// Over by the time limit (or a missed waypoint, or straying).
    TimeOut,
}

/// One task's rules.
pub trait TaskRules: Send + std::fmt::Debug {
    /// Starts an episode: builds its field (grid tasks), places the robot, sets the goal.
    fn spawn(&mut self, scene: Scene<'_>, rng: &mut Pcg64);

    /// Fills the task's parts of the observation (the route's waypoint) at `pose`; the grid is
    /// the world's.
    fn observe(&self, _pose: Pose2, _obs: &mut ObservationBuilder) {}

    /// Judges a step: adds the reward terms earned and says whether the episode is over.
    fn judge(&mut self, step: &StepFacts, weights: &RewardWeights, out: &mut RewardTerms)
        -> Ending;

    /// The share of the time left (of the episode, or of the current waypoint's deadline), for
    /// an asymmetric critic.
    fn time_left(&self, t_s: f64) -> f64;

    /// The goal in the world, for an asymmetric critic (none: the observation already is it).
    fn goal(&self) -> Option<[f64; 2]> {
        None
    }

    /// Row change: the route the `row_change` node would build for this episode.
    fn row_change_route(&self) -> Option<&RowChangeRoute> {
        None
    }
}
