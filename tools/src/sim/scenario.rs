//! Random episode scenarios: the route an NMPC expert follows, or the row a row-change starts
//! from, and the robot's spawn pose. Seeded: episode `k` of seed `s` is always the same.
use rand::{Rng, RngExt};

use phantom_core::twin::TwinState;

/// Settings of the random routes.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteScenario {
    /// Waypoints per route (the thesis' field episodes reached at least 13).
    pub waypoints: usize,
    /// Spacing between waypoints, m (min, max).
    pub spacing_m: (f64, f64),
    /// Heading change between legs, rad (± this).
    pub max_turn_rad: f64,
}

impl Default for RouteScenario {
    fn default() -> Self {
        Self {
            waypoints: 13,
            spacing_m: (1.0, 2.5),
            max_turn_rad: 0.8,
        }
    }
}

/// A random spawn pose near the origin, at rest.
pub fn spawn(rng: &mut impl Rng) -> TwinState {
    TwinState {
        x_m: rng.random_range(-0.5..0.5),
        y_m: rng.random_range(-0.5..0.5),
        theta_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    }
}

/// A random route starting ahead of `start`: legs of random length and bounded turns, so the
/// NMPC sees straight rows, gentle curves and sharp corners.
pub fn route(s: &RouteScenario, start: &TwinState, rng: &mut impl Rng) -> Vec<[f64; 2]> {
    let mut heading = start.theta_rad + rng.random_range(-0.3..0.3);
    let mut p = [start.x_m, start.y_m];
    (0..s.waypoints)
        .map(|_| {
            let d = rng.random_range(s.spacing_m.0..s.spacing_m.1);
            p = [p[0] + d * heading.cos(), p[1] + d * heading.sin()];
            heading += rng.random_range(-s.max_turn_rad..s.max_turn_rad);
            p
        })
        .collect()
}
