//! LiDAR emulation against closed-form cases, and through the real grid builder.
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use super::*;
use crate::grid::{GridBuilder, GridSettings, Levelling};
use crate::world::{Circle, Field, FieldSettings};

fn stem(x: f64, y: f64, r: f64, h: f64) -> Circle {
    Circle {
        x_m: x,
        y_m: y,
        radius_m: r,
        height_m: h,
    }
}

fn noiseless() -> LidarSettings {
    LidarSettings {
        range_noise_std_m: 0.0,
        ..LidarSettings::default()
    }
}

fn ranges(lidar: &LidarEmulator, index: &CircleIndex, pose: Pose2) -> Vec<f32> {
    let mut out = Vec::new();
    lidar.scan_ranges(index, &pose, &mut Pcg64Mcg::seed_from_u64(0), &mut out);
    out
}

#[test]
fn grid_and_lidar_defaults_agree() {
    assert_eq!(LidarSettings::default().validate(), Ok(()));
    assert_eq!(
        GridSettings::default().lidar_extrinsic.translation_m,
        [0.0, 0.0, LidarSettings::default().lidar_height_m]
    );
}

#[test]
fn single_stem_hit_at_closed_form_range_on_its_beam_only() {
    let lidar = LidarEmulator::new(noiseless()).expect("valid");
    // Beam 100 points at -180° + 100·2° = 20° in the lidar frame; robot heading 0.5 rad.
    let az = lidar.beam_azimuth_rad(100).expect("beam");
    assert!((az - 20f64.to_radians()).abs() < 1e-12);
    let (theta, d, r) = (0.5, 2.0, 0.05);
    let (ox, oy) = (1.0, -1.0);
    let index = CircleIndex::new(
        vec![stem(
            ox + d * (theta + az).cos(),
            oy + d * (theta + az).sin(),
            r,
            1.1,
        )],
        0.25,
    );
    let rs = ranges(
        &lidar,
        &index,
        Pose2 {
            x_m: ox,
            y_m: oy,
            theta_rad: theta,
        },
    );
    let nb = 180;
    for c in 0..3 {
        for b in 0..nb {
            let got = rs[c * nb + b];
            if b == 100 {
                assert!(
                    (f64::from(got) - (d - r)).abs() < 1e-6,
                    "channel {c}: {got}"
                );
            } else {
                // The stem subtends ±1.43°, less than the 2° to the neighbouring beams.
                assert_eq!(got, f32::INFINITY, "channel {c} beam {b}");
            }
        }
    }
    // The points: one per channel at the stem's near side, at the channel's height.
    let mut pts = Vec::new();
    lidar.points_from_ranges(&rs, &mut pts);
    assert_eq!(pts.len(), 3);
    for (p, h) in pts.iter().zip([0.25, 0.60, 1.00]) {
        assert!((f64::from(p[0]) - (d - r) * az.cos()).abs() < 1e-5);
        assert!((f64::from(p[1]) - (d - r) * az.sin()).abs() < 1e-5);
        assert!((f64::from(p[2]) - (h - 0.45)).abs() < 1e-6);
    }
}

#[test]
fn max_range_height_and_ground_are_respected() {
    let lidar = LidarEmulator::new(noiseless()).expect("valid");
    let at0 = Pose2::default();
    let far = CircleIndex::new(vec![stem(4.06, 0.0, 0.05, 2.0)], 0.25);
    assert!(ranges(&lidar, &far, at0).iter().all(|r| r.is_infinite()));
    let near = CircleIndex::new(vec![stem(4.04, 0.0, 0.05, 2.0)], 0.25);
    assert!((ranges(&lidar, &near, at0)[90] - 3.99).abs() < 1e-5);
    // A 0.5 m plant is seen by the 0.25 m channel only.
    let short = CircleIndex::new(vec![stem(1.0, 0.0, 0.05, 0.5)], 0.25);
    let rs = ranges(&lidar, &short, at0);
    assert!((rs[90] - 0.95).abs() < 1e-6);
    assert!(rs[180 + 90].is_infinite() && rs[360 + 90].is_infinite());
    // A channel tilted down 0.2 rad from 0.45 m meets the ground at 0.45/tan(0.2), every beam.
    let tilted = LidarEmulator::new(LidarSettings {
        channels: vec![LidarChannel {
            height_m: 0.45,
            elevation_rad: -0.2,
        }],
        ..noiseless()
    })
    .expect("valid");
    let rs = ranges(&tilted, &CircleIndex::new(vec![], 0.25), at0);
    let t = 0.45 / 0.2f64.tan();
    assert!(rs.iter().all(|r| (f64::from(*r) - t).abs() < 1e-5));
    let mut pts = Vec::new();
    tilted.points_from_ranges(&rs, &mut pts);
    assert!(
        pts.iter().all(|p| (p[2] + 0.45).abs() < 1e-5),
        "ground is at z = -0.45"
    );
}

#[test]
fn noise_and_dropout_statistics_match_the_settings() {
    // A big drum fills about a fifth of the view: many returns per scan.
    let index = CircleIndex::new(vec![stem(2.0, 0.0, 1.0, 2.0)], 0.25);
    let clean = ranges(
        &LidarEmulator::new(noiseless()).expect("valid"),
        &index,
        Pose2::default(),
    );
    let sigma = 0.02;
    let noisy = LidarEmulator::new(LidarSettings {
        range_noise_std_m: sigma,
        dropout_probability: 0.2,
        ..LidarSettings::default()
    })
    .expect("valid");
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    let (mut n, mut sum, mut sum2, mut dropped, mut total) = (0.0, 0.0, 0.0, 0usize, 0usize);
    let mut out = Vec::new();
    for _ in 0..100 {
        noisy.scan_ranges(&index, &Pose2::default(), &mut rng, &mut out);
        for (a, b) in clean.iter().zip(&out) {
            if a.is_finite() {
                total += 1;
                if b.is_finite() {
                    let e = f64::from(*b) - f64::from(*a);
                    n += 1.0;
                    sum += e;
                    sum2 += e * e;
                } else {
                    dropped += 1;
                }
            } else {
                assert!(b.is_infinite(), "noise never creates a return");
            }
        }
    }
    let mean = sum / n;
    let std = (sum2 / n - mean * mean).sqrt();
    let drop_rate = dropped as f64 / total as f64;
    assert!(total > 5000, "{total} returns");
    assert!(mean.abs() < 0.002, "mean {mean}");
    assert!((std / sigma - 1.0).abs() < 0.05, "std {std}");
    assert!((drop_rate - 0.2).abs() < 0.02, "dropout {drop_rate}");
    // Same seed, same scan.
    let mut a = Vec::new();
    let mut b = Vec::new();
    noisy.scan_ranges(
        &index,
        &Pose2::default(),
        &mut Pcg64Mcg::seed_from_u64(3),
        &mut a,
    );
    noisy.scan_ranges(
        &index,
        &Pose2::default(),
        &mut Pcg64Mcg::seed_from_u64(3),
        &mut b,
    );
    assert_eq!(a, b);
}

/// A scan of a row field, through the real grid builder: every occupied stem-band cell is at a
/// stem, and the nearby stems of both neighbouring rows are in the grid.
#[test]
fn row_scan_builds_a_grid_with_the_stems_in_their_cells() {
    let fs = FieldSettings {
        plant_spacing_m: 0.25,
        plant_jitter_m: 0.0,
        gap_probability: 0.0,
        stem_diameter_mean_m: 0.05,
        stem_diameter_std_m: 0.0,
        pose: Pose2 {
            x_m: 3.0,
            y_m: -1.0,
            theta_rad: 0.3,
        },
        ..FieldSettings::default()
    };
    let field = Field::generate(&fs, &mut Pcg64Mcg::seed_from_u64(5)).expect("valid");
    // In corridor 1, 3.1 m down the rows, heading along them plus 0.1 rad.
    let (x_m, y_m) = field.corridor_point(1, 3.1);
    let pose = Pose2 {
        x_m,
        y_m,
        theta_rad: 0.4,
    };
    let lidar = LidarEmulator::new(noiseless()).expect("valid");
    let (mut rs, mut pts) = (Vec::new(), Vec::new());
    lidar.scan(
        field.index(),
        &pose,
        &mut Pcg64Mcg::seed_from_u64(0),
        &mut rs,
        &mut pts,
    );
    let mut builder = GridBuilder::new(GridSettings::default()).expect("valid");
    let grid = builder.build_from_points(pts.iter().copied(), &Levelling::NONE, 0);
    let (sin, cos) = pose.theta_rad.sin_cos();
    let body = |c: &Circle| {
        let (wx, wy) = (c.x_m - pose.x_m, c.y_m - pose.y_m);
        (cos * wx + sin * wy, -sin * wx + cos * wy)
    };
    let stems_body: Vec<(f64, f64)> = field.stems().iter().map(body).collect();
    // A hit lies on a stem's surface, so its cell's centre is within half a cell diagonal plus
    // the stem radius of the stem's axis (stems just outside the grid count too).
    let gs = GridSettings::default();
    let reach = gs.resolution_m * std::f64::consts::FRAC_1_SQRT_2 + 0.025 + 1e-6;
    let near_a_stem = |ix: usize, iy: usize| {
        let cx = gs.origin_x_m + (ix as f64 + 0.5) * gs.resolution_m;
        let cy = gs.origin_y_m + (iy as f64 + 0.5) * gs.resolution_m;
        stems_body
            .iter()
            .any(|&(sx, sy)| (sx - cx).hypot(sy - cy) <= reach)
    };
    let mut occupied = 0;
    for band in 0..2 {
        for iy in 0..grid.cells_y() {
            for ix in 0..grid.cells_x() {
                if grid.hits(band, ix, iy).unwrap_or(0) > 0 {
                    occupied += 1;
                    assert!(
                        near_a_stem(ix, iy),
                        "band {band} cell ({ix}, {iy}) has no stem"
                    );
                }
            }
        }
    }
    assert!(occupied > 20, "{occupied} occupied cells");
    let (mut near, mut seen) = (0, 0);
    for c in field.stems() {
        let (bx, by) = body(c);
        if bx.abs() < 0.6 && by.abs() < 0.5 {
            near += 1;
            let (ix, iy) = grid.cell_of(bx, by).expect("inside the grid");
            let hit = (ix.saturating_sub(1)..=ix + 1)
                .flat_map(|x| (iy.saturating_sub(1)..=iy + 1).map(move |y| (x, y)))
                .any(|(x, y)| grid.hits(0, x, y).unwrap_or(0) > 0);
            seen += usize::from(hit);
        }
    }
    assert!(near >= 8, "{near} stems near the robot");
    assert_eq!(
        seen, near,
        "every stem beside the robot is in the stem band"
    );
}
