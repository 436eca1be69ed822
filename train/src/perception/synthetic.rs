//! Artificial labelled scans from the twin's field, with what real fields have and the twin's
//! training fields lack: leaves and weeds in the corridor, gaps, row spacing 0.55–0.9 m,
//! headings ±0.6 rad, offsets, a partial field of view and beam dropout.
//!
//! One scan: a [`Field`] of three rows (spacing, plant spacing, jitter and gaps drawn), leaves
//! (discs of 1–6 cm radius within 0.2 m of a row, toward the corridor) and weeds (anywhere in
//! the corridor) added as cylinders; the robot placed in the middle corridor at a drawn
//! heading and offset; the twin's [`LidarEmulator`] as a planar 2D LiDAR like the real
//! TerraSentia's (270°, 1,081 beams, one plane at 0.3 m, 1 cm noise, dropout drawn); the returns
//! cropped to a drawn window (the real plots show −0.25…3.0 m ahead, 1.0 m left, 1.2 m right).
//! The labels are the field's own row lines in the robot frame, so they are exact.
use rand::{Rng, RngExt};
use rand_pcg::Pcg64;

use phantom_core::world::{
    Circle, CircleIndex, Field, FieldSettings, LidarChannel, LidarEmulator, LidarSettings, Pose2,
};

use super::scan::{LabelledScan, RowLine, Split};
use super::PerceptionError;

/// The ranges artificial scans are drawn from (defaults: issue 26's list).
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSettings {
    /// Row spacing, m. Default [0.55, 0.9].
    pub row_spacing_m: [f64; 2],
    /// |Heading| of the robot relative to the rows, rad. Default 0.6.
    pub max_heading_rad: f64,
    /// |Offset| from the centre line as a share of the half spacing. Default 0.6.
    pub max_offset_share: f64,
    /// Plant spacing along a row, m. Default [0.04, 0.15].
    pub plant_spacing_m: [f64; 2],
    /// Probability that a gap starts at a plant. Default [0.0, 0.05].
    pub gap_probability: [f64; 2],
    /// Leaves per metre of row. Default [0, 25].
    pub leaves_per_m: [f64; 2],
    /// Weeds per metre of corridor. Default [0, 3].
    pub weeds_per_m: [f64; 2],
    /// Beam dropout probability. Default [0.0, 0.4].
    pub dropout: [f64; 2],
    /// The view's rear edge, m (x from −this). Default [0.1, 1.5].
    pub view_back_m: [f64; 2],
    /// The view's front edge, m. Default [1.2, 3.0].
    pub view_front_m: [f64; 2],
    /// The view's half-width on each side (drawn per side), m. Default [0.8, 1.5].
    pub view_side_m: [f64; 2],
}

impl Default for SyntheticSettings {
    fn default() -> Self {
        Self {
            row_spacing_m: [0.55, 0.9],
            max_heading_rad: 0.6,
            max_offset_share: 0.6,
            plant_spacing_m: [0.04, 0.15],
            gap_probability: [0.0, 0.05],
            leaves_per_m: [0.0, 25.0],
            weeds_per_m: [0.0, 3.0],
            dropout: [0.0, 0.4],
            view_back_m: [0.1, 1.5],
            view_front_m: [1.2, 3.0],
            view_side_m: [0.8, 1.5],
        }
    }
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// The real TerraSentia's 2D LiDAR as the emulator draws it: 270°, 1,081 beams, one
/// horizontal plane 0.3 m above the ground, at base_link's origin.
pub fn planar_lidar(dropout: f64) -> LidarSettings {
    LidarSettings {
        fov_rad: 1.5 * std::f64::consts::PI,
        beams_per_channel: 1081,
        channels: vec![LidarChannel {
            height_m: 0.3,
            elevation_rad: 0.0,
        }],
        lidar_height_m: 0.3,
        max_range_m: 4.0,
        range_noise_std_m: 0.01,
        dropout_probability: dropout,
    }
}

/// One artificial labelled scan, drawn from `rng`.
pub fn synthetic_scan(
    id: String,
    s: &SyntheticSettings,
    rng: &mut Pcg64,
) -> Result<LabelledScan, PerceptionError> {
    let spacing = uniform(rng, s.row_spacing_m);
    let field_settings = FieldSettings {
        rows: 3,
        row_spacing_m: spacing,
        row_length_m: 12.0,
        plant_spacing_m: uniform(rng, s.plant_spacing_m),
        plant_jitter_m: 0.03,
        gap_probability: uniform(rng, s.gap_probability),
        gap_length_m: [0.1, 0.8],
        ..FieldSettings::default()
    };
    let field = Field::generate(&field_settings, rng)?;
    let mut circles: Vec<Circle> = field.index().circles().to_vec();
    let len = field_settings.row_length_m;
    // Leaves: toward the corridor from each row, within 0.2 m.
    let leaves = (uniform(rng, s.leaves_per_m) * len) as usize;
    for row in 0..3u32 {
        for _ in 0..leaves {
            let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
            circles.push(Circle {
                x_m: uniform(rng, [0.0, len]),
                y_m: f64::from(row) * spacing + side * uniform(rng, [0.0, 0.2]),
                radius_m: uniform(rng, [0.01, 0.06]),
                height_m: 1.0,
            });
        }
    }
    let weeds = (uniform(rng, s.weeds_per_m) * len) as usize;
    for k in 0..2u32 {
        for _ in 0..weeds {
            circles.push(Circle {
                x_m: uniform(rng, [0.0, len]),
                y_m: (f64::from(k) + uniform(rng, [0.15, 0.85])) * spacing,
                radius_m: uniform(rng, [0.01, 0.04]),
                height_m: 0.5,
            });
        }
    }
    let index = CircleIndex::new(circles, 0.25);
    // The robot in corridor 0 (between rows 0 and 1, centre line y = s/2), row 2 beyond its
    // left row.
    let heading = uniform(rng, [-s.max_heading_rad, s.max_heading_rad]);
    let offset = uniform(rng, [-s.max_offset_share, s.max_offset_share]) * 0.5 * spacing;
    let pose = Pose2 {
        x_m: uniform(rng, [3.0, len - 4.0]),
        y_m: 0.5 * spacing + offset,
        theta_rad: heading,
    };
    let lidar = LidarEmulator::new(planar_lidar(uniform(rng, s.dropout)))?;
    let (mut ranges, mut points) = (Vec::new(), Vec::new());
    lidar.scan(&index, &pose, rng, &mut ranges, &mut points);
    let back = -uniform(rng, s.view_back_m);
    let front = uniform(rng, s.view_front_m);
    let (left, right) = (uniform(rng, s.view_side_m), -uniform(rng, s.view_side_m));
    let points_xy_m = points
        .iter()
        .filter(|p| {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            x >= back && x <= front && y <= left && y >= right
        })
        .map(|p| [p[0], p[1]])
        .collect();
    // Rows 1 (left of corridor 0) and 0 (right), along field x, in the robot frame.
    let (sn, cs) = pose.theta_rad.sin_cos();
    let to_robot = |x: f64, y: f64| {
        let (dx, dy) = (x - pose.x_m, y - pose.y_m);
        [(cs * dx + sn * dy) as f32, (-sn * dx + cs * dy) as f32]
    };
    let row = |y: f64| RowLine {
        a_m: to_robot(pose.x_m, y),
        b_m: to_robot(pose.x_m + 1.0, y),
    };
    Ok(LabelledScan {
        id,
        split: Split::Train,
        points_xy_m,
        points_xyz_m: Vec::new(),
        left_row: row(spacing),
        right_row: row(0.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn artificial_scans_carry_their_drawn_geometry() {
        let mut rng = Pcg64::seed_from_u64(5);
        let s = SyntheticSettings::default();
        for k in 0..20 {
            let scan = synthetic_scan(format!("s{k}"), &s, &mut rng).expect("scan");
            let g = scan.geometry().expect("a corridor");
            assert!(g.heading_rad.abs() <= 0.6 + 1e-9, "{g:?}");
            assert!((0.55..=0.9).contains(&g.spacing_m), "{g:?}");
            assert!(g.offset_m.abs() <= 0.6 * 0.5 * g.spacing_m + 1e-6, "{g:?}");
            assert!(
                scan.points_xy_m.len() > 50,
                "{} points",
                scan.points_xy_m.len()
            );
            // Most returns lie near a row line (the rest are leaves and weeds).
            let near = scan
                .points_xy_m
                .iter()
                .filter(|p| {
                    [scan.left_row, scan.right_row].iter().any(|r| {
                        let (ax, ay) = (f64::from(r.a_m[0]), f64::from(r.a_m[1]));
                        let (dx, dy) = (f64::from(r.b_m[0]) - ax, f64::from(r.b_m[1]) - ay);
                        ((f64::from(p[0]) - ax) * dy - (f64::from(p[1]) - ay) * dx).abs()
                            / dx.hypot(dy)
                            < 0.25
                    })
                })
                .count();
            assert!(
                near * 2 > scan.points_xy_m.len(),
                "{near} of {}",
                scan.points_xy_m.len()
            );
        }
        // Seeded: the same seed, the same scan.
        let a = synthetic_scan("a".into(), &s, &mut Pcg64::seed_from_u64(9)).expect("scan");
        let b = synthetic_scan("a".into(), &s, &mut Pcg64::seed_from_u64(9)).expect("scan");
        assert_eq!(a, b);
    }
}
