//! The crop field: parallel (optionally curved) rows of stems with gaps, and obstacles in the
//! corridors between rows.
//!
//! Field frame: row `i` (0-based) runs along +x from x = 0 to `row_length_m` at
//! `y = i·row_spacing_m + κ·x²/2` (κ = `row_curvature_per_m`, the rows' curvature at their
//! start; all rows bend alike). Corridor `k` is the free lane between rows `k` and `k + 1`.
//! [`FieldSettings::pose`] places the field frame in the world (row pose randomization).
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::circle::Circle;
use super::goal::GoalRegion;
use super::index::CircleIndex;
use crate::settings_error::{finite, positive_finite, SettingsError};

/// A planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Pose2 {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub theta_rad: f64,
}

/// Obstacles placed in the corridors (a fallen plant, a stone, an irrigation riser).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleSettings {
    /// How many, each in a random corridor. Default 0.
    pub count: u32,
    /// Diameter range [min, max], m, drawn uniformly. Default [0.05, 0.30].
    pub diameter_m: [f64; 2],
    /// Height, m. Default 0.5.
    pub height_m: f64,
    /// Largest lateral offset from the corridor's centre line, m. Default 0.1.
    pub lateral_offset_m: f64,
}

impl Default for ObstacleSettings {
    fn default() -> Self {
        Self {
            count: 0,
            diameter_m: [0.05, 0.30],
            height_m: 0.5,
            lateral_offset_m: 0.1,
        }
    }
}

/// How a field is laid out; [`Field::generate`] draws the random parts (stem positions,
/// diameters, heights, gaps, obstacles) from a seeded RNG.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldSettings {
    /// Pose of the field frame in the world. Default: the world origin.
    pub pose: Pose2,
    /// Number of rows, ≥ 2. Default 4 (three corridors).
    pub rows: u32,
    /// Distance between rows, m. Default 0.76 (30 in, soybean and corn).
    pub row_spacing_m: f64,
    /// Row length, m; the end of row is at x = `row_length_m`. Default 10.
    pub row_length_m: f64,
    /// Distance between plants along a row, m, ≥ 0.01. Default 0.10.
    pub plant_spacing_m: f64,
    /// Uniform jitter of each plant's position, ± m, along and across the row. Default 0.02.
    pub plant_jitter_m: f64,
    /// Mean stem diameter, m. Default 0.012 (late-stage soybean).
    pub stem_diameter_mean_m: f64,
    /// Standard deviation of the (normal) stem diameter, m. Default 0.003.
    pub stem_diameter_std_m: f64,
    /// Smallest stem diameter drawn (the normal is clipped here), m. Default 0.004.
    pub stem_diameter_min_m: f64,
    /// Plant height range [min, max], m, drawn uniformly. Default [0.6, 1.1].
    pub plant_height_m: [f64; 2],
    /// Curvature of the rows at x = 0, 1/m (positive bends toward +y). Default 0.
    pub row_curvature_per_m: f64,
    /// Probability that a gap (missing plants) starts at a plant. Default 0.01.
    pub gap_probability: f64,
    /// Gap length range [min, max], m. Default [0.2, 1.0].
    pub gap_length_m: [f64; 2],
    /// Obstacles in the corridors.
    pub obstacles: ObstacleSettings,
    /// Cell side of the spatial index, m. Default 0.25 (a few stems per cell).
    pub index_cell_m: f64,
}

impl Default for FieldSettings {
    fn default() -> Self {
        Self {
            pose: Pose2::default(),
            rows: 4,
            row_spacing_m: 0.76,
            row_length_m: 10.0,
            plant_spacing_m: 0.10,
            plant_jitter_m: 0.02,
            stem_diameter_mean_m: 0.012,
            stem_diameter_std_m: 0.003,
            stem_diameter_min_m: 0.004,
            plant_height_m: [0.6, 1.1],
            row_curvature_per_m: 0.0,
            gap_probability: 0.01,
            gap_length_m: [0.2, 1.0],
            obstacles: ObstacleSettings::default(),
            index_cell_m: 0.25,
        }
    }
}

fn range(field: &str, [lo, hi]: [f64; 2], min: f64) -> Result<(), SettingsError> {
    if lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi {
        Ok(())
    } else {
        Err(SettingsError::new(
            field,
            format!("must be finite [min, max] with {min} <= min <= max, found [{lo}, {hi}]"),
        ))
    }
}

impl FieldSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        finite("pose.x_m", self.pose.x_m)?;
        finite("pose.y_m", self.pose.y_m)?;
        finite("pose.theta_rad", self.pose.theta_rad)?;
        if self.rows < 2 || self.rows > 1000 {
            return Err(SettingsError::new(
                "rows",
                format!("must be in 2..=1000, found {}", self.rows),
            ));
        }
        positive_finite("row_spacing_m", self.row_spacing_m)?;
        positive_finite("row_length_m", self.row_length_m)?;
        if !(self.plant_spacing_m.is_finite() && self.plant_spacing_m >= 0.01) {
            return Err(SettingsError::new(
                "plant_spacing_m",
                format!("must be finite and >= 0.01, found {}", self.plant_spacing_m),
            ));
        }
        if self.row_length_m / self.plant_spacing_m * f64::from(self.rows) > 1e6 {
            return Err(SettingsError::new(
                "plant_spacing_m",
                "more than a million plants: use a smaller field",
            ));
        }
        range("plant_jitter_m", [0.0, self.plant_jitter_m], 0.0)?;
        positive_finite("stem_diameter_mean_m", self.stem_diameter_mean_m)?;
        range("stem_diameter_std_m", [0.0, self.stem_diameter_std_m], 0.0)?;
        positive_finite("stem_diameter_min_m", self.stem_diameter_min_m)?;
        range("plant_height_m", self.plant_height_m, 0.0)?;
        finite("row_curvature_per_m", self.row_curvature_per_m)?;
        if !(0.0..=1.0).contains(&self.gap_probability) {
            return Err(SettingsError::new(
                "gap_probability",
                format!("must be in [0, 1], found {}", self.gap_probability),
            ));
        }
        range("gap_length_m", self.gap_length_m, 0.0)?;
        range("obstacles.diameter_m", self.obstacles.diameter_m, 0.0)?;
        positive_finite("obstacles.height_m", self.obstacles.height_m)?;
        range(
            "obstacles.lateral_offset_m",
            [0.0, self.obstacles.lateral_offset_m],
            0.0,
        )?;
        positive_finite("index_cell_m", self.index_cell_m)
    }
}

/// A generated field: its cylinders, spatially indexed, and its geometry for goals and spawns.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    settings: FieldSettings,
    index: CircleIndex,
    stems: usize,
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

impl Field {
    /// Lays out the field of `settings`, drawing the random parts from `rng`.
    pub fn generate<R: Rng + ?Sized>(
        settings: &FieldSettings,
        rng: &mut R,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        let s = settings;
        let plants = (s.row_length_m / s.plant_spacing_m).floor() as usize + 1;
        let mut circles = Vec::with_capacity(plants * s.rows as usize);
        for row in 0..s.rows {
            let y_row = f64::from(row) * s.row_spacing_m;
            let mut gap_until_m = f64::NEG_INFINITY;
            for k in 0..plants {
                let x_nominal = k as f64 * s.plant_spacing_m;
                if x_nominal < gap_until_m {
                    continue;
                }
                if rng.random::<f64>() < s.gap_probability {
                    gap_until_m = x_nominal + uniform(rng, s.gap_length_m);
                    continue;
                }
                let jx = s.plant_jitter_m * (2.0 * rng.random::<f64>() - 1.0);
                let jy = s.plant_jitter_m * (2.0 * rng.random::<f64>() - 1.0);
                let n: f64 = rng.sample(StandardNormal);
                let d =
                    (s.stem_diameter_mean_m + s.stem_diameter_std_m * n).max(s.stem_diameter_min_m);
                let x = (x_nominal + jx).clamp(0.0, s.row_length_m);
                let (wx, wy) = field_to_world(s, x, y_row + jy + row_bend(s, x));
                circles.push(Circle {
                    x_m: wx,
                    y_m: wy,
                    radius_m: 0.5 * d,
                    height_m: uniform(rng, s.plant_height_m),
                });
            }
        }
        let stems = circles.len();
        let o = &s.obstacles;
        for _ in 0..o.count {
            let corridor = rng.random_range(0..s.rows - 1);
            let x = uniform(
                rng,
                [1.0f64.min(s.row_length_m), (s.row_length_m - 1.0).max(0.0)],
            );
            let lateral = o.lateral_offset_m * (2.0 * rng.random::<f64>() - 1.0);
            let y = (f64::from(corridor) + 0.5) * s.row_spacing_m + row_bend(s, x) + lateral;
            let (wx, wy) = field_to_world(s, x, y);
            circles.push(Circle {
                x_m: wx,
                y_m: wy,
                radius_m: 0.5 * uniform(rng, o.diameter_m),
                height_m: o.height_m,
            });
        }
        Ok(Self {
            settings: s.clone(),
            index: CircleIndex::new(circles, s.index_cell_m),
            stems,
        })
    }

    /// The settings it was laid out with.
    pub fn settings(&self) -> &FieldSettings {
        &self.settings
    }

    /// Its cylinders, indexed.
    pub fn index(&self) -> &CircleIndex {
        &self.index
    }

    /// The stems (the first cylinders of [`CircleIndex::circles`]).
    pub fn stems(&self) -> &[Circle] {
        &self.index.circles()[..self.stems]
    }

    /// The obstacles (the cylinders after the stems).
    pub fn obstacles(&self) -> &[Circle] {
        &self.index.circles()[self.stems..]
    }

    /// Number of corridors (rows − 1).
    pub fn corridors(&self) -> u32 {
        self.settings.rows - 1
    }

    /// A world point on corridor `k`'s centre line at field x `x_m` (any x: before the rows'
    /// start or past their end, the line continues).
    pub fn corridor_point(&self, k: u32, x_m: f64) -> (f64, f64) {
        let s = &self.settings;
        let y =
            (f64::from(k) + 0.5) * s.row_spacing_m + row_bend(s, x_m.clamp(0.0, s.row_length_m));
        field_to_world(s, x_m, y)
    }

    /// The world pose at the start of corridor `k`, `back_m` before the first plants, facing
    /// along the rows.
    pub fn corridor_entry(&self, k: u32, back_m: f64) -> Pose2 {
        let (x_m, y_m) = self.corridor_point(k, -back_m);
        Pose2 {
            x_m,
            y_m,
            theta_rad: self.settings.pose.theta_rad,
        }
    }

    /// The goal of driving corridor `k` to its end: a disk of `radius_m` on the centre line
    /// `beyond_m` past the row end.
    pub fn end_of_row_goal(&self, k: u32, beyond_m: f64, radius_m: f64) -> GoalRegion {
        let (x_m, y_m) = self.corridor_point(k, self.settings.row_length_m + beyond_m);
        GoalRegion { x_m, y_m, radius_m }
    }

    /// The goal of a row change from corridor `k` into the neighbour on side `left` (toward
    /// +y in the field frame): a disk of `radius_m` on the neighbour's centre line, `inside_m`
    /// back inside the rows from their end. `None` when there is no such neighbour.
    pub fn next_row_goal(
        &self,
        k: u32,
        left: bool,
        inside_m: f64,
        radius_m: f64,
    ) -> Option<GoalRegion> {
        let next = if left {
            k.checked_add(1)?
        } else {
            k.checked_sub(1)?
        };
        if next >= self.corridors() {
            return None;
        }
        let (x_m, y_m) = self.corridor_point(next, self.settings.row_length_m - inside_m);
        Some(GoalRegion { x_m, y_m, radius_m })
    }
}

fn row_bend(s: &FieldSettings, x_m: f64) -> f64 {
    0.5 * s.row_curvature_per_m * x_m * x_m
}

fn field_to_world(s: &FieldSettings, x_m: f64, y_m: f64) -> (f64, f64) {
    let (sin, cos) = s.pose.theta_rad.sin_cos();
    (
        s.pose.x_m + cos * x_m - sin * y_m,
        s.pose.y_m + sin * x_m + cos * y_m,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(FieldSettings::default().validate(), Ok(()));
    }

    #[test]
    fn layout_follows_the_settings() {
        let s = FieldSettings {
            gap_probability: 0.0,
            plant_jitter_m: 0.0,
            obstacles: ObstacleSettings {
                count: 5,
                ..ObstacleSettings::default()
            },
            ..FieldSettings::default()
        };
        let f = Field::generate(&s, &mut Pcg64Mcg::seed_from_u64(1)).expect("valid");
        assert_eq!(f.stems().len(), 4 * 101);
        assert_eq!(f.obstacles().len(), 5);
        for c in f.stems() {
            let row = (c.y_m / 0.76).round();
            assert!((c.y_m - row * 0.76).abs() < 1e-12);
            assert!(c.radius_m >= 0.002 && c.height_m >= 0.6 && c.height_m <= 1.1);
        }
        // Gaps remove plants; the same seed gives the same field.
        let g = FieldSettings {
            gap_probability: 0.05,
            ..FieldSettings::default()
        };
        let a = Field::generate(&g, &mut Pcg64Mcg::seed_from_u64(2)).expect("valid");
        let b = Field::generate(&g, &mut Pcg64Mcg::seed_from_u64(2)).expect("valid");
        assert_eq!(a, b);
        assert!(a.stems().len() < 4 * 101 - 20);
    }

    #[test]
    fn goals_and_entry_follow_the_field_pose() {
        let s = FieldSettings {
            pose: Pose2 {
                x_m: 1.0,
                y_m: 2.0,
                theta_rad: std::f64::consts::FRAC_PI_2,
            },
            ..FieldSettings::default()
        };
        let f = Field::generate(&s, &mut Pcg64Mcg::seed_from_u64(3)).expect("valid");
        let e = f.corridor_entry(0, 0.5);
        assert!((e.x_m - (1.0 - 0.38)).abs() < 1e-12 && (e.y_m - 1.5).abs() < 1e-12);
        let g = f.end_of_row_goal(0, 0.5, 0.3);
        assert!(g.contains(1.0 - 0.38, 2.0 + 10.5));
        let n = f
            .next_row_goal(0, true, 0.5, 0.3)
            .expect("corridor 1 exists");
        assert!(n.contains(1.0 - 0.76 - 0.38, 2.0 + 9.5));
        assert_eq!(f.next_row_goal(0, false, 0.5, 0.3), None);
        assert_eq!(f.next_row_goal(2, true, 0.5, 0.3), None);
    }
}
