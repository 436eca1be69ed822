//! The sparse reward terms of eq. (4)–(6), each named, weighted in the task params and logged
//! apart. A step's reward is the sum of the terms it earned, added in [`RewardTerm::ALL`]'s
//! order (the order the tasks earn them in), so a weight of 0 switches a term off.
use serde::{Deserialize, Serialize};

/// One reward term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardTerm {
    /// Waypoint task, r^g of eq. (4): per waypoint reached.
    WaypointReached,
    /// Waypoint task, r^t of eq. (4): a waypoint not reached within its deadline (terminal).
    WaypointMissed,
    /// Row change, r^a of eq. (6): per step commanded backwards.
    Reversing,
    /// Row change: per waypoint of the maneuver's route reached before the goal (eq. (4)'s
    /// r^g on the route; 0 = eq. (6), the goal alone).
    RouteWaypoint,
    /// Grid tasks, r^c: the footprint touched a stem or obstacle (terminal).
    Collision,
    /// Grid tasks, r^g: the goal region reached (terminal).
    GoalReached,
    /// Grid tasks, r^t: the time limit passed or the robot strayed from its route (terminal).
    TimeOut,
    /// Every task: per step whose decoded command lies outside the demonstrations' support
    /// (the `ood_support.json` measure). Stage II earns it, not the environment: only PPO
    /// knows the decoder the command came from.
    OutOfSupport,
}

impl RewardTerm {
    /// Every term, in the order a step adds them.
    pub const ALL: [RewardTerm; 8] = [
        RewardTerm::WaypointReached,
        RewardTerm::WaypointMissed,
        RewardTerm::Reversing,
        RewardTerm::RouteWaypoint,
        RewardTerm::Collision,
        RewardTerm::GoalReached,
        RewardTerm::TimeOut,
        RewardTerm::OutOfSupport,
    ];

    /// The term's name in params files and logs.
    pub fn name(self) -> &'static str {
        match self {
            RewardTerm::WaypointReached => "waypoint_reached",
            RewardTerm::WaypointMissed => "waypoint_missed",
            RewardTerm::Reversing => "reversing",
            RewardTerm::RouteWaypoint => "route_waypoint",
            RewardTerm::Collision => "collision",
            RewardTerm::GoalReached => "goal_reached",
            RewardTerm::TimeOut => "time_out",
            RewardTerm::OutOfSupport => "out_of_support",
        }
    }
}

/// The weight of each term (reward per occurrence). Defaults: the thesis' ±1 sparse terms; the
/// dense reversing penalty and the route's waypoints off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Default 1.
    pub waypoint_reached: f32,
    /// Default −1.
    pub waypoint_missed: f32,
    /// −w_a of eq. (6). Default 0.
    pub reversing: f32,
    /// Default 0.
    pub route_waypoint: f32,
    /// Default −1.
    pub collision: f32,
    /// Default 1.
    pub goal_reached: f32,
    /// Default −1: eq. (6) prints no r^t, but the thesis ends both grid tasks "negatively
    /// (collision or time-out)", and with a time-out worth 0 the row-change policy learns to
    /// wait in the headland rather than risk the row's mouth (measured: 20 % training success
    /// after 250k steps, every failure a time-out).
    pub time_out: f32,
    /// Default 0 (the thesis' sparse rewards). Negative: the thesis' "dense reward intended to
    /// penalize unexpected actions", made general — a policy trained across robots the
    /// demonstrations never drove finds latents whose decoded commands no expert gave.
    pub out_of_support: f32,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            waypoint_reached: 1.0,
            waypoint_missed: -1.0,
            reversing: 0.0,
            route_waypoint: 0.0,
            collision: -1.0,
            goal_reached: 1.0,
            time_out: -1.0,
            out_of_support: 0.0,
        }
    }
}

impl RewardWeights {
    /// The weight of `term`.
    pub fn weight(&self, term: RewardTerm) -> f32 {
        match term {
            RewardTerm::WaypointReached => self.waypoint_reached,
            RewardTerm::WaypointMissed => self.waypoint_missed,
            RewardTerm::Reversing => self.reversing,
            RewardTerm::RouteWaypoint => self.route_waypoint,
            RewardTerm::Collision => self.collision,
            RewardTerm::GoalReached => self.goal_reached,
            RewardTerm::TimeOut => self.time_out,
            RewardTerm::OutOfSupport => self.out_of_support,
        }
    }

    /// Checks every weight is finite; the error names the first that is not.
    pub fn validate(&self) -> Result<(), phantom_core::SettingsError> {
        match RewardTerm::ALL
            .into_iter()
            .find(|t| !self.weight(*t).is_finite())
        {
            Some(t) => Err(phantom_core::SettingsError::new(
                t.name(),
                format!("must be finite, found {}", self.weight(t)),
            )),
            None => Ok(()),
        }
    }
}

/// What one step earned, by term, and in all.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    by_term: [f32; RewardTerm::ALL.len()],
    total: f32,
}

impl RewardTerms {
    /// Adds `count` occurrences of `term` at its weight.
    pub fn earn(&mut self, weights: &RewardWeights, term: RewardTerm, count: f32) {
        let r = weights.weight(term) * count;
        self.by_term[term as usize] += r;
        self.total += r;
    }

    /// The step's reward: every earned term, summed in the order earned.
    pub fn total(&self) -> f32 {
        self.total
    }

    /// What `term` contributed.
    pub fn of(&self, term: RewardTerm) -> f32 {
        self.by_term[term as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_weight_switches_a_term_off_and_names_round_trip() {
        let w = RewardWeights {
            reversing: -0.05,
            ..RewardWeights::default()
        };
        let mut r = RewardTerms::default();
        r.earn(&w, RewardTerm::Reversing, 1.0);
        r.earn(&w, RewardTerm::RouteWaypoint, 2.0);
        r.earn(&w, RewardTerm::Collision, 1.0);
        assert_eq!(r.of(RewardTerm::RouteWaypoint), 0.0);
        assert_eq!(r.total(), -0.05 - 1.0);
        for t in RewardTerm::ALL {
            let yaml = serde_norway::to_string(&t).expect("serialises");
            assert_eq!(yaml.trim(), t.name());
        }
        let bad = RewardWeights {
            time_out: f32::NAN,
            ..RewardWeights::default()
        };
        assert!(bad
            .validate()
            .expect_err("time_out")
            .to_string()
            .contains("time_out"));
    }
}
