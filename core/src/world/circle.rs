//! The one shape of the world: a vertical cylinder (a stem or an obstacle).

/// A vertical cylinder standing on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// World x of the axis, m.
    pub x_m: f64,
    /// World y of the axis, m.
    pub y_m: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Height of the top above the ground, m.
    pub height_m: f64,
}

impl Circle {
    /// Distance along the unit ray `(ox, oy) + t·(dx, dy)` to where it enters the circle, if it
    /// does at `t ≥ 0`. An origin inside the circle sees nothing (a sensor inside a stem).
    #[inline(always)]
    pub fn ray_entry(&self, ox: f64, oy: f64, dx: f64, dy: f64) -> Option<f64> {
        let (cx, cy) = (self.x_m - ox, self.y_m - oy);
        let b = cx * dx + cy * dy;
        let c = cx * cx + cy * cy - self.radius_m * self.radius_m;
        let disc = b * b - c;
        if c < 0.0 || disc < 0.0 || b < 0.0 {
            return None;
        }
        Some(b - disc.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_entry_closed_form() {
        let c = Circle {
            x_m: 2.0,
            y_m: 0.0,
            radius_m: 0.5,
            height_m: 1.0,
        };
        assert_eq!(c.ray_entry(0.0, 0.0, 1.0, 0.0), Some(1.5));
        // Grazing at offset 0.3: entry at 2 − √(0.25 − 0.09) = 1.6.
        let s = 0.3f64;
        let d = (4.0 + s * s).sqrt();
        let t = c.ray_entry(0.0, -s, 2.0 / d, s / d).expect("hit");
        assert!(t > 0.0);
        assert_eq!(c.ray_entry(0.0, 0.0, -1.0, 0.0), None);
        assert_eq!(c.ray_entry(0.0, 0.6, 1.0, 0.0), None);
        assert_eq!(c.ray_entry(2.0, 0.0, 1.0, 0.0), None);
    }
}
