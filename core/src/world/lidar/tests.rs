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

/// The reference: every beam of every channel against every circle, the entry found from the
/// perpendicular foot of the circle's axis (not the emulator's quadratic), plus the ground.
/// `None` where nothing is within max range.
fn brute_force(lidar: &LidarEmulator, circles: &[Circle], pose: Pose2) -> Vec<Option<f64>> {
    let s = lidar.settings();
    let nb = s.beams_per_channel as usize;
    let mut out = Vec::new();
    for ch in &s.channels {
        let tan = ch.elevation_rad.tan();
        for b in 0..nb {
            let az = lidar.beam_azimuth_rad(b).expect("beam");
            let (dy, dx) = (pose.theta_rad + az).sin_cos();
            let mut best = if tan < 0.0 && ch.height_m > 0.0 {
                -ch.height_m / tan
            } else {
                f64::INFINITY
            };
            for c in circles {
                let (vx, vy) = (c.x_m - pose.x_m, c.y_m - pose.y_m);
                let along = vx * dx + vy * dy;
                let across = vx * dy - vy * dx;
                let inside = vx.hypot(vy) < c.radius_m;
                if inside || along < 0.0 || across.abs() > c.radius_m {
                    continue;
                }
                let t = along - (c.radius_m * c.radius_m - across * across).sqrt();
                let z = ch.height_m + t * tan;
                if z >= 0.0 && z < c.height_m && t < best {
                    best = t;
                }
            }
            out.push((best <= s.max_range_m).then_some(best));
        }
    }
    out
}

/// Asserts the emulator's noiseless scan equals the reference beam by beam; returns the scan.
fn assert_matches_reference(
    lidar: &LidarEmulator,
    circles: &[Circle],
    pose: Pose2,
    what: &str,
) -> Vec<f32> {
    let index = CircleIndex::new(circles.to_vec(), 0.25);
    let got = ranges(lidar, &index, pose);
    let want = brute_force(lidar, circles, pose);
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        match w {
            Some(w) => assert!(
                (f64::from(*g) - w).abs() <= 1e-4,
                "{what}: beam {i}: got {g}, reference {w}"
            ),
            None => assert!(g.is_infinite(), "{what}: beam {i}: got {g}, reference none"),
        }
    }
    got
}

/// A seeded uniform draw in [lo, hi).
fn draw(rng: &mut Pcg64Mcg, lo: f64, hi: f64) -> f64 {
    use rand::RngExt;
    lo + (hi - lo) * rng.random::<f64>()
}

/// On many seeded worlds (generated fields, stray circles of all sizes, some around the
/// robot), poses and lidar layouts (partial and full fans, 1 to 361 beams, tilted channels,
/// short and long max ranges), the z-buffer scan has the reference's hits and misses and its
/// ranges within 1e-4 m.
#[test]
fn zbuffer_matches_brute_force_on_random_worlds() {
    use rand::RngExt;
    let mut rng = Pcg64Mcg::seed_from_u64(2024);
    let (mut hits, mut misses, mut range_misses) = (0usize, 0usize, 0usize);
    for world in 0..60 {
        let fs = FieldSettings {
            rows: rng.random_range(2..6),
            row_length_m: draw(&mut rng, 1.0, 8.0),
            row_curvature_per_m: draw(&mut rng, -0.1, 0.1),
            pose: Pose2 {
                x_m: draw(&mut rng, -2.0, 2.0),
                y_m: draw(&mut rng, -2.0, 2.0),
                theta_rad: draw(&mut rng, -3.2, 3.2),
            },
            obstacles: crate::world::ObstacleSettings {
                count: rng.random_range(0..4),
                ..Default::default()
            },
            ..FieldSettings::default()
        };
        let field = Field::generate(&fs, &mut rng).expect("valid");
        let mut circles = field.index().circles().to_vec();
        let (px, py) = field.corridor_point(0, draw(&mut rng, -1.0, 6.0));
        let pose = Pose2 {
            x_m: px + draw(&mut rng, -0.5, 0.5),
            y_m: py + draw(&mut rng, -0.5, 0.5),
            theta_rad: draw(&mut rng, -4.0, 4.0),
        };
        for _ in 0..rng.random_range(0..30) {
            let (a, d) = (draw(&mut rng, -3.2, 3.2), draw(&mut rng, 0.0, 5.0));
            circles.push(stem(
                pose.x_m + d * a.cos(),
                pose.y_m + d * a.sin(),
                draw(&mut rng, 0.001, 0.6),
                draw(&mut rng, 0.1, 1.5),
            ));
        }
        let channels = (0..rng.random_range(1..5))
            .map(|_| LidarChannel {
                height_m: draw(&mut rng, 0.0, 1.2),
                elevation_rad: if rng.random::<bool>() {
                    0.0
                } else {
                    draw(&mut rng, -0.4, 0.4)
                },
            })
            .collect();
        let settings = LidarSettings {
            fov_rad: if world % 3 == 0 {
                draw(&mut rng, 0.05, std::f64::consts::TAU)
            } else {
                std::f64::consts::TAU
            },
            beams_per_channel: [1, 2, 7, 180, 361][rng.random_range(0..5)],
            channels,
            max_range_m: draw(&mut rng, 0.5, 6.0),
            ..noiseless()
        };
        let lidar = LidarEmulator::new(settings).expect("valid");
        let got = assert_matches_reference(&lidar, &circles, pose, &format!("world {world}"));
        let full = brute_force(
            &LidarEmulator::new(LidarSettings {
                max_range_m: 1e3,
                ..lidar.settings().clone()
            })
            .expect("valid"),
            &circles,
            pose,
        );
        for (g, f) in got.iter().zip(&full) {
            match (g.is_finite(), f.is_some()) {
                (true, _) => hits += 1,
                (false, true) => range_misses += 1,
                (false, false) => misses += 1,
            }
        }
    }
    assert!(
        hits > 5000 && misses > 5000 && range_misses > 1500,
        "{hits} hits, {misses} misses, {range_misses} beyond max range"
    );
}

/// The edge cases by construction: beams grazing a stem just inside and just outside its
/// radius, entries just inside and beyond max range, a circle straddling the ±π seam of a full
/// fan, and circles reaching into a partial fan's edge beams from outside it.
#[test]
fn zbuffer_edge_cases_match_brute_force() {
    let lidar = LidarEmulator::new(noiseless()).expect("valid");
    let pose = Pose2 {
        x_m: 0.3,
        y_m: -0.7,
        theta_rad: 2.5,
    };
    let beam_dir = |lidar: &LidarEmulator, b: usize| {
        let (s, c) = (pose.theta_rad + lidar.beam_azimuth_rad(b).expect("beam")).sin_cos();
        (c, s)
    };
    // Grazing: the axis at 1e-7 of the radius inside / outside beam 37's line, 2.5 m out.
    let (dx, dy) = beam_dir(&lidar, 37);
    let r = 0.006;
    for (k, scale) in [(true, 1.0 - 1e-7), (false, 1.0 + 1e-7)] {
        let (ax, ay) = (
            pose.x_m + 2.5 * dx - r * scale * dy,
            pose.y_m + 2.5 * dy + r * scale * dx,
        );
        let got = assert_matches_reference(&lidar, &[stem(ax, ay, r, 1.1)], pose, "graze");
        assert_eq!(got[37].is_finite(), k, "graze inside: {k}");
        assert_eq!(
            got.iter().filter(|r| r.is_finite()).count(),
            if k { 3 } else { 0 }
        );
    }
    // Max range: the entry 1e-6 m inside and beyond 4 m.
    for (k, entry) in [(true, 4.0 - 1e-6), (false, 4.0 + 1e-6)] {
        let d = entry + r;
        let c = stem(pose.x_m + d * dx, pose.y_m + d * dy, r, 1.1);
        let got = assert_matches_reference(&lidar, &[c], pose, "max range");
        assert_eq!(got[37].is_finite(), k, "within max range: {k}");
    }
    // The seam: beam 0 is at −180°, beam 179 at +178°; a drum straight behind covers both.
    let back = pose.theta_rad + std::f64::consts::PI;
    let drum = stem(
        pose.x_m + 1.5 * back.cos(),
        pose.y_m + 1.5 * back.sin(),
        0.2,
        1.1,
    );
    let got = assert_matches_reference(&lidar, &[drum], pose, "seam");
    for b in [0, 1, 178, 179] {
        assert!(got[b].is_finite(), "seam beam {b}");
    }
    // A stem at +179.5°, on the far side of the seam from beam 0 (0.5° away) and 1.5° from
    // beam 179, subtending ±1°: beam 0 only.
    let az = pose.theta_rad + 179.5f64.to_radians();
    let c = stem(
        az.cos() + pose.x_m,
        az.sin() + pose.y_m,
        1f64.to_radians().sin(),
        1.1,
    );
    let got = assert_matches_reference(&lidar, &[c], pose, "seam stem");
    assert!(got[0].is_finite() && got[179].is_infinite());
    // The lidar on a circle's edge (it sees it at range 0 over half a turn), and at the
    // centre of a circle of radius 0 (every beam at range 0).
    let at = Pose2 {
        x_m: 0.5,
        y_m: 0.0,
        theta_rad: 0.0,
    };
    let got = assert_matches_reference(&lidar, &[stem(0.75, 0.0, 0.25, 1.1)], at, "edge");
    assert!(got.iter().filter(|r| r.is_finite()).count() >= 3 * 90);
    let got = assert_matches_reference(&lidar, &[stem(0.5, 0.0, 0.0, 1.1)], at, "point");
    assert!(got.iter().all(|r| *r == 0.0));
    // A partial fan of 10 beams over 90°: stems just outside either edge reach the edge beam.
    let fan = LidarEmulator::new(LidarSettings {
        fov_rad: std::f64::consts::FRAC_PI_2,
        beams_per_channel: 10,
        ..noiseless()
    })
    .expect("valid");
    for (edge, side) in [(0usize, -1.0), (9, 1.0)] {
        let az = pose.theta_rad + side * (45f64 + 0.5).to_radians();
        for (k, r) in [(true, 0.01), (false, 0.008)] {
            // At 1 m, 0.5° off the edge beam is 8.7 mm across.
            let c = stem(pose.x_m + az.cos(), pose.y_m + az.sin(), r, 1.1);
            let got = assert_matches_reference(&fan, &[c], pose, "fan edge");
            assert_eq!(got[edge].is_finite(), k, "edge beam {edge}, radius {r}");
        }
    }
}

#[test]
fn mid360_scans_have_a_point_per_ray_with_the_misses_at_the_origin() {
    let s = LidarSettings::mid360();
    assert_eq!(s.validate(), Ok(()));
    assert_eq!(
        s.channels.len() as u32 * s.beams_per_channel,
        LidarSettings::MID360_RAYS
    );
    let el: Vec<f64> = s
        .channels
        .iter()
        .map(|c| c.elevation_rad.to_degrees())
        .collect();
    assert!((el[0] + 7.0).abs() < 1e-9 && (el[el.len() - 1] - 52.0).abs() < 1e-9);
    let field =
        Field::generate(&FieldSettings::default(), &mut Pcg64Mcg::seed_from_u64(0)).expect("valid");
    let lidar = LidarEmulator::new(s).expect("valid");
    let pose = field.corridor_entry(0, -1.0);
    let (mut rs, mut returns, mut all) = (Vec::new(), Vec::new(), Vec::new());
    lidar.scan_ranges(
        field.index(),
        &pose,
        &mut Pcg64Mcg::seed_from_u64(1),
        &mut rs,
    );
    lidar.points_from_ranges(&rs, &mut returns);
    lidar.points_with_misses(&rs, &mut all);
    assert_eq!(all.len(), LidarSettings::MID360_RAYS as usize);
    let hits: Vec<[f32; 3]> = all.iter().copied().filter(|p| *p != [0.0; 3]).collect();
    assert_eq!(hits, returns, "the returns, in the same order");
    assert!(returns.len() > 2_500, "{} returns", returns.len());
    // The grid drops the misses as the Livox driver's "no return": the same grid either way.
    let mut builder = GridBuilder::new(GridSettings::default()).expect("valid");
    let a = builder
        .build_from_points(returns.iter().copied(), &Levelling::NONE, 0)
        .counts()
        .to_vec();
    let b = builder.build_from_points(all.iter().copied(), &Levelling::NONE, 0);
    assert_eq!(a, b.counts());
    assert_eq!(b.stats().zero, (all.len() - returns.len()) as u64);
}
