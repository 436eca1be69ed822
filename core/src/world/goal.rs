//! Goal regions: where an episode succeeds (the end of a row, the entry of the next one).

/// A disk on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GoalRegion {
    /// World x of the centre, m.
    pub x_m: f64,
    /// World y of the centre, m.
    pub y_m: f64,
    /// Radius, m.
    pub radius_m: f64,
}

impl GoalRegion {
    /// Whether the point (world, m) is inside (boundary included).
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        dx * dx + dy * dy <= self.radius_m * self.radius_m
    }
}
