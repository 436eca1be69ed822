//! The robot's footprint and its collision check against the world's cylinders.
use serde::{Deserialize, Serialize};

use super::field::Pose2;
use super::index::CircleIndex;
use crate::settings_error::{positive_finite, SettingsError};

/// A rectangle centred on base_link, aligned with the body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Footprint {
    /// Along x, m. Default 0.51 (TerraSentia).
    pub length_m: f64,
    /// Along y, m. Default 0.35 (TerraSentia).
    pub width_m: f64,
}

impl Default for Footprint {
    fn default() -> Self {
        Self {
            length_m: 0.51,
            width_m: 0.35,
        }
    }
}

impl Footprint {
    /// Checks both sides.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("length_m", self.length_m)?;
        positive_finite("width_m", self.width_m)
    }

    /// Whether the footprint at `pose` touches or overlaps any cylinder: a circle meets the
    /// rectangle when its centre, in the body frame, is within its radius of the nearest point
    /// of the rectangle.
    pub fn collides(&self, index: &CircleIndex, pose: &Pose2) -> bool {
        let (hx, hy) = (0.5 * self.length_m, 0.5 * self.width_m);
        let r = hx.hypot(hy);
        let (sin, cos) = pose.theta_rad.sin_cos();
        let mut hit = false;
        index.for_each_near(
            pose.x_m - r,
            pose.y_m - r,
            pose.x_m + r,
            pose.y_m + r,
            |c| {
                let (wx, wy) = (c.x_m - pose.x_m, c.y_m - pose.y_m);
                let (bx, by) = (cos * wx + sin * wy, -sin * wx + cos * wy);
                let (nx, ny) = (bx - bx.clamp(-hx, hx), by - by.clamp(-hy, hy));
                hit |= nx * nx + ny * ny <= c.radius_m * c.radius_m;
            },
        );
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Circle;

    #[test]
    fn collision_with_a_stem() {
        let stem = |x, y| Circle {
            x_m: x,
            y_m: y,
            radius_m: 0.01,
            height_m: 1.0,
        };
        let f = Footprint::default();
        let at = |x, y, th| Pose2 {
            x_m: x,
            y_m: y,
            theta_rad: th,
        };
        // Stem 0.5 m ahead: the front edge is at 0.255, the stem's near side at 0.49.
        let index = CircleIndex::new(vec![stem(0.5, 0.0)], 0.25);
        assert!(!f.collides(&index, &at(0.0, 0.0, 0.0)));
        // Moved 0.235 m forward: front edge 0.49 touches the stem's near side.
        assert!(f.collides(&index, &at(0.236, 0.0, 0.0)));
        assert!(!f.collides(&index, &at(0.234, 0.0, 0.0)));
        // Turned 90°: the stem is now beside the robot, 0.5 m from its axis, half-width 0.175.
        assert!(!f.collides(&index, &at(0.0, 0.0, std::f64::consts::FRAC_PI_2)));
        assert!(f.collides(&index, &at(0.5 - 0.18, 0.0, std::f64::consts::FRAC_PI_2)));
        // A stem beside the body, 0.18 m from the axis, touches (half-width 0.175 + r 0.01).
        let index = CircleIndex::new(vec![stem(0.1, 0.18)], 0.25);
        assert!(f.collides(&index, &at(0.0, 0.0, 0.0)));
        let index = CircleIndex::new(vec![stem(0.1, 0.19)], 0.25);
        assert!(!f.collides(&index, &at(0.0, 0.0, 0.0)));
    }
}
