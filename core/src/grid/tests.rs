//! Closed-form checks of the grid builder.
use glam::{DMat3, DVec3, EulerRot};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, PointCloudError, Quaternion, Time};

use super::*;

/// Lidar at the default mount: base_link = lidar + (0, 0, 0.45).
const MOUNT_Z_M: f32 = 0.45;

fn builder() -> GridBuilder {
    GridBuilder::new(GridSettings::default()).expect("default settings are valid")
}

fn header() -> Header {
    Header {
        stamp: Time {
            sec: 12,
            nanosec: 500,
        },
        frame_id: "livox_frame".into(),
    }
}

fn livox(points: &[[f32; 3]]) -> Vec<LivoxPoint> {
    points
        .iter()
        .enumerate()
        .map(|(i, &[x, y, z])| LivoxPoint {
            x,
            y,
            z,
            intensity: 10.0,
            tag: 0x10,
            line: (i % 4) as u8,
            timestamp: 1.7e18 + i as f64,
        })
        .collect()
}

/// Cells holding a hit, as (band, ix, iy, hits).
fn occupied(g: &BandGrid) -> Vec<(usize, usize, usize, u16)> {
    let mut v = Vec::new();
    for b in 0..g.bands() {
        for iy in 0..g.cells_y() {
            for ix in 0..g.cells_x() {
                let h = g.hits(b, ix, iy).expect("inside");
                if h > 0 {
                    v.push((b, ix, iy, h));
                }
            }
        }
    }
    v
}

#[test]
fn point_lands_in_expected_cell_and_band() {
    let mut b = builder();
    // base_link (1.025, -0.475, 0.60): ix = (1.025 + 1.6) / 0.05 = 52.5 → 52,
    // iy = (-0.475 + 1.6) / 0.05 = 22.5 → 22, z in band 1 [0.40, 0.80).
    let g = b.build_from_points([[1.025, -0.475, 0.60 - MOUNT_Z_M]], &Levelling::NONE, 7);
    assert_eq!(occupied(g), vec![(1, 52, 22, 1)]);
    assert_eq!(g.cell_of(1.025, -0.475), Some((52, 22)));
    assert_eq!(g.stats().inserted, 1);
    assert_eq!(g.stamp_ns(), 7);
    // Row-major, x fastest, band-major.
    let n = 64 * 64;
    assert_eq!(g.counts()[n + 22 * 64 + 52], 1);
}

#[test]
fn overlapping_bands_count_in_each_and_gaps_in_none() {
    let s = GridSettings {
        height_bands_m: vec![[0.0, 1.0], [0.5, 1.5], [2.0, 3.0]],
        ..GridSettings::default()
    };
    let mut b = GridBuilder::new(s).expect("valid");
    let g = b.build_from_points(
        [
            [1.025, 1.025, 0.75 - MOUNT_Z_M],
            [1.025, 1.025, 1.75 - MOUNT_Z_M],
        ],
        &Levelling::NONE,
        0,
    );
    assert_eq!(occupied(g), vec![(0, 52, 52, 1), (1, 52, 52, 1)]);
    assert_eq!(g.stats().outside_bands, 1);
}

#[test]
fn extrinsic_rotation_and_translation_apply() {
    // Lidar yawed +90° and 0.2 m forward: lidar x is base y.
    let s = GridSettings {
        lidar_extrinsic: Extrinsic {
            translation_m: [0.2, 0.0, 0.5],
            rpy_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
        },
        ..GridSettings::default()
    };
    let mut b = GridBuilder::new(s).expect("valid");
    // Lidar (1.025, -0.425, -0.3) → base (0.2 + 0.425, 1.025, 0.2) = (0.625, 1.025, 0.2).
    let g = b.build_from_points([[1.025, -0.425, -0.3]], &Levelling::NONE, 0);
    // ix = (0.625 + 1.6) / 0.05 = 44.5, iy = 52.5.
    assert_eq!(occupied(g), vec![(0, 44, 52, 1)]);
}

/// A little scene of posts in base_link, at cell centres and mid-band heights so that a
/// float rounding at a border cannot move a point.
fn scene_base() -> Vec<DVec3> {
    let mut v = Vec::new();
    for i in 0..12 {
        let x = -1.475 + 0.25 * i as f64;
        for (y, z) in [(0.375, 0.25), (-0.375, 0.6), (0.875, 1.1), (-1.125, 0.3)] {
            if x.abs() > 0.4 {
                v.push(DVec3::new(x, y, z));
            }
        }
    }
    v
}

#[test]
fn pitched_and_rolled_cloud_levels_to_the_level_grid() {
    let scene = scene_base();
    let mount = DVec3::new(0.0, 0.0, MOUNT_Z_M as f64);
    let level_points: Vec<[f32; 3]> = scene
        .iter()
        .map(|p| (*p - mount).as_vec3().to_array())
        .collect();
    let mut b = builder();
    let level = b
        .build_from_points(level_points, &Levelling::NONE, 0)
        .clone();
    assert_eq!(level.stats().inserted, scene.len() as u64);

    // The robot rolled 0.08 rad, pitched 0.15 rad nose down, heading 0.7 rad: the scene,
    // fixed in the gravity-aligned frame, is seen by the tilted sensor as
    // p_lidar = R_lᵀ·p_grid − t (R_l the yaw-free part of the body orientation).
    let (roll, pitch, yaw) = (0.08, 0.15, 0.7);
    let r_l = DMat3::from_euler(EulerRot::ZYX, 0.0, pitch, roll);
    let tilted: Vec<[f32; 3]> = scene
        .iter()
        .map(|p| (r_l.transpose() * *p - mount).as_vec3().to_array())
        .collect();
    let q = glam::DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll);
    let imu = Quaternion {
        x: q.x,
        y: q.y,
        z: q.z,
        w: q.w,
    };
    let lev = b.levelling_from_imu(&imu).expect("unit quaternion");
    let levelled = b.build_from_points(tilted.iter().copied(), &lev, 0).clone();
    assert_eq!(occupied(&levelled), occupied(&level));

    // Without levelling the tilted scan is a different grid: the test can fail.
    let unlevelled = b.build_from_points(tilted, &Levelling::NONE, 0);
    assert_ne!(occupied(unlevelled), occupied(&level));
}

#[test]
fn self_filter_removes_body_points() {
    let body = [
        [0.1, 0.05, 0.3 - MOUNT_Z_M],
        [-0.25, -0.15, 0.2 - MOUNT_Z_M],
        [0.29, 0.19, 0.5 - MOUNT_Z_M],
    ];
    let outside = [0.325, 0.0, 0.3 - MOUNT_Z_M]; // just ahead of the front bound
    let mut b = builder();
    let g = b.build_from_points(body.iter().copied().chain([outside]), &Levelling::NONE, 0);
    assert_eq!(g.stats().self_filtered, 3, "{:?}", g.stats());
    assert_eq!(g.stats().inserted, 1);
    assert_eq!(occupied(g), vec![(0, 38, 32, 1)]);

    // With the filter off the body shows up.
    let mut s = GridSettings::default();
    s.self_filter.enabled = false;
    let mut b = GridBuilder::new(s).expect("valid");
    let g = b.build_from_points(body, &Levelling::NONE, 0);
    assert_eq!(g.stats().self_filtered, 0);
    assert_eq!(g.stats().inserted, 3);
}

#[test]
fn non_finite_zero_and_out_of_range_points_are_dropped() {
    let pts = [
        [f32::NAN, 1.0, 0.0],
        [1.0, f32::INFINITY, 0.0],
        [1.0, 0.0, f32::NEG_INFINITY],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],  // inside the 0.15 m blind zone
        [10.5, 0.0, 0.0], // beyond 10 m
        [5.0, 5.0, 0.0],  // off the 3.2 m grid
    ];
    let cloud = livox_cloud(header(), &livox(&pts));
    let mut b = builder();
    let g = b
        .build_from_cloud(&cloud, &Levelling::NONE, 1)
        .expect("valid cloud");
    let s = *g.stats();
    assert_eq!(
        s,
        BuildStats {
            points_in: 8,
            non_finite: 3,
            zero: 2,
            out_of_range: 2,
            outside_grid: 1,
            ..BuildStats::default()
        }
    );
    assert!(occupied(g).is_empty());
    let mut obs = vec![1.0f32; g.observation_len()];
    g.write_observation(&mut obs).expect("right length");
    assert!(obs.iter().all(|v| *v == 0.0));
}

fn livox_scan(n: usize) -> Vec<LivoxPoint> {
    // A Mid-360-like scan: rings at 4 elevations over 360°, ranges 0.5..8 m.
    (0..n)
        .map(|i| {
            let az = i as f32 * 0.618_034 * std::f32::consts::TAU;
            let el = [-0.3f32, -0.1, 0.1, 0.3][i % 4];
            let r = 0.5 + 7.5 * ((i * 7919) % 1000) as f32 / 1000.0;
            LivoxPoint {
                x: r * el.cos() * az.cos(),
                y: r * el.cos() * az.sin(),
                z: r * el.sin(),
                intensity: 20.0,
                tag: 0x10,
                line: (i % 4) as u8,
                timestamp: 1.7e18 + i as f64 * 5e3,
            }
        })
        .collect()
}

#[test]
fn livox_cloud_of_20k_points_builds_same_as_plain_points() {
    let pts = livox_scan(20_000);
    let cloud = livox_cloud(header(), &pts);
    let mut b = builder();
    let from_cloud = b
        .build_from_cloud(&cloud, &Levelling::NONE, 42)
        .expect("valid cloud")
        .clone();
    let s = from_cloud.stats();
    assert_eq!(s.points_in, 20_000);
    assert_eq!(
        s.non_finite
            + s.zero
            + s.out_of_range
            + s.self_filtered
            + s.outside_grid
            + s.outside_bands
            + s.inserted,
        20_000
    );
    assert!(s.inserted > 500, "{s:?}");
    let plain = b
        .build_from_points(pts.iter().map(|p| [p.x, p.y, p.z]), &Levelling::NONE, 42)
        .clone();
    assert_eq!(plain, from_cloud);
}

#[test]
fn rebuild_clears_the_previous_scan() {
    let mut b = builder();
    b.build_from_points([[1.025, 1.025, 0.0]], &Levelling::NONE, 1);
    let g = b.build_from_points([[-1.025, -1.025, 0.0]], &Levelling::NONE, 2);
    assert_eq!(occupied(g), vec![(1, 11, 11, 1)]);
    assert_eq!(g.stats().points_in, 1);
}

#[test]
fn bad_cloud_is_a_typed_error_and_keeps_the_previous_grid() {
    let mut b = builder();
    b.build_from_points([[1.025, 1.025, 0.0]], &Levelling::NONE, 1);
    let before = b.grid().clone();

    let mut cloud = livox_cloud(header(), &livox(&[[1.0, 1.0, 0.0]]));
    cloud.fields.retain(|f| f.name != "z");
    let err = b
        .build_from_cloud(&cloud, &Levelling::NONE, 2)
        .expect_err("no z");
    assert!(matches!(
        err,
        GridError::Cloud(PointCloudError::MissingField { ref name, .. }) if name == "z"
    ));
    assert!(err.to_string().contains("`z`"), "{err}");

    let mut cloud = livox_cloud(header(), &livox(&[[1.0, 1.0, 0.0]; 3]));
    cloud.data.truncate(60);
    assert!(matches!(
        b.build_from_cloud(&cloud, &Levelling::NONE, 2),
        Err(GridError::Cloud(PointCloudError::DataTooShort { .. }))
    ));
    assert_eq!(b.grid(), &before);
}

#[test]
fn occupancy_msg_export() {
    let s = GridSettings {
        hits_saturation: 4,
        ..GridSettings::default()
    };
    let mut b = GridBuilder::new(s).expect("valid");
    let p = |z: f32| [1.025f32, 0.025, z - MOUNT_Z_M];
    // Cell (52, 32): 2 hits in band 0, 5 in band 2.
    let pts = [p(0.2), p(0.2), p(1.0), p(1.0), p(1.0), p(1.0), p(1.0)];
    let g = b.build_from_points(pts, &Levelling::NONE, 3_000_000_123);
    let i = 32 * 64 + 52;

    let m0 = g.to_occupancy_msg(Channel::Band(0)).expect("band 0");
    assert_eq!(m0.data.len(), 64 * 64);
    assert_eq!(m0.data[i], 50);
    assert_eq!(m0.data.iter().filter(|v| **v != 0).count(), 1);
    assert_eq!(m0.info.width, 64);
    assert_eq!(m0.info.height, 64);
    assert!((m0.info.resolution - 0.05).abs() < 1e-9);
    assert_eq!(m0.info.origin.position.x, -1.6);
    assert_eq!(m0.header.frame_id, "base_link");
    assert_eq!(
        m0.header.stamp,
        Time {
            sec: 3,
            nanosec: 123
        }
    );
    let mut mx = m0.clone();
    g.write_occupancy_msg(Channel::MaxOverBands, &mut mx)
        .expect("max");
    assert_eq!(mx.data[i], 100);
    assert_eq!(mx.data.iter().filter(|v| **v != 0).count(), 1);
    assert!(matches!(
        g.to_occupancy_msg(Channel::Band(3)),
        Err(GridError::NoSuchBand { band: 3, bands: 3 })
    ));

    let mut obs = vec![0.0; g.observation_len()];
    g.write_observation(&mut obs).expect("length");
    assert_eq!(obs[i], 0.5);
    assert_eq!(obs[2 * 64 * 64 + i], 1.0);
    assert_eq!(obs.iter().filter(|v| **v != 0.0).count(), 2);
    assert!(matches!(
        g.write_observation(&mut [0.0; 3]),
        Err(GridError::ObservationLength { found: 3, .. })
    ));
}

#[test]
fn bad_settings_are_refused_by_the_builder() {
    let s = GridSettings {
        cells_x: 0,
        ..GridSettings::default()
    };
    assert_eq!(
        GridBuilder::new(s).map(|_| ()).map_err(|e| e.field),
        Err("cells_x".to_owned())
    );
}
