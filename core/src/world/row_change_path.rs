//! The nominal row change in a [`Field`]'s geometry: out of a corridor, a half circle over the
//! headland, and back into the neighbour corridor on the left. The row-change task spawns
//! along it and places its goal from it; `phantom demo --task row-change` starts its
//! maneuvers where it starts.
use super::{Field, FieldSettings, Pose2};

/// Row change: the maneuver starts this far before the row end, m.
pub const ROW_CHANGE_START_M: f64 = 1.0;
/// Row change: straight distance past the row end before the nominal half circle, m (as the
/// row-change expert's default `exit_distance_m`).
pub const ROW_CHANGE_EXIT_M: f64 = 0.5;
/// Row change: the goal disk's centre this far back inside the neighbour corridor, m.
pub const ROW_CHANGE_GOAL_INSIDE_M: f64 = 1.0;
/// Row change: goal radius, m.
pub const ROW_CHANGE_GOAL_RADIUS_M: f64 = 0.4;

/// The nominal left row change from corridor `k` (what the row-change expert drives, in the
/// field's geometry): along the corridor's centre line from [`ROW_CHANGE_START_M`] before the
/// row end to [`ROW_CHANGE_EXIT_M`] past it, a half circle of radius row_spacing / 2 over the
/// headland, and straight back along corridor k + 1's centre line to its mouth (the row end;
/// the goal lies [`ROW_CHANGE_GOAL_INSIDE_M`] further in).
#[derive(Debug, Clone)]
pub struct RowChangePath {
    field: FieldSettings,
    k: u32,
}

/// The nominal row change from corridor `k` into `k + 1` of `field`.
pub fn row_change_path(field: &Field, k: u32) -> RowChangePath {
    RowChangePath {
        field: field.settings().clone(),
        k,
    }
}

impl RowChangePath {
    fn straight_m(&self) -> f64 {
        ROW_CHANGE_START_M + ROW_CHANGE_EXIT_M
    }

    fn radius_m(&self) -> f64 {
        0.5 * self.field.row_spacing_m
    }

    /// Total length from the start to the neighbour's mouth, m (the first leg counted along
    /// the field's x).
    pub fn length_m(&self) -> f64 {
        self.straight_m() + std::f64::consts::PI * self.radius_m() + ROW_CHANGE_EXIT_M
    }

    /// The pose at progress `u` ∈ [0, 1] of [`RowChangePath::length_m`], heading along the path.
    pub fn at(&self, u: f64) -> Pose2 {
        use std::f64::consts::PI;
        let f = &self.field;
        let (l, r) = (f.row_length_m, self.radius_m());
        // Field frame: corridor k's centre line, bent as its rows up to the row end
        // (y = y_k + κx²/2) and continued parallel past it (as `Field::corridor_point`).
        let y_k = (f64::from(self.k) + 0.5) * f.row_spacing_m;
        let bend = |x: f64| 0.5 * f.row_curvature_per_m * x.clamp(0.0, l).powi(2);
        let s = u.clamp(0.0, 1.0) * self.length_m();
        let arc = PI * r;
        let x_exit = l + ROW_CHANGE_EXIT_M;
        let (x, y, th) = if s <= self.straight_m() {
            let x = l - ROW_CHANGE_START_M + s;
            let slope = if x < l {
                f.row_curvature_per_m * x
            } else {
                0.0
            };
            (x, y_k + bend(x), slope.atan())
        } else if s <= self.straight_m() + arc {
            let phi = (s - self.straight_m()) / r;
            (
                x_exit + r * phi.sin(),
                y_k + bend(l) + r - r * phi.cos(),
                phi,
            )
        } else {
            let back = s - self.straight_m() - arc;
            (x_exit - back, y_k + bend(l) + 2.0 * r, PI)
        };
        let (sin, cos) = f.pose.theta_rad.sin_cos();
        Pose2 {
            x_m: f.pose.x_m + cos * x - sin * y,
            y_m: f.pose.y_m + sin * x + cos * y,
            theta_rad: f.pose.theta_rad + th,
        }
    }
}
