//! A labelled scan into the robot's grid, exactly as the `under_canopy` node projects a cloud:
//! the scan becomes a Livox `xfer_format 0` PointCloud2 in the LiDAR frame and goes through
//! `GridBuilder::build_from_cloud` (level ground: no IMU tilt) and
//! `BandGrid::write_observation`, the two calls of the node's `on_cloud`.
//!
//! A planar scan's point (x, y) becomes one point per height band at the band's middle height
//! (base_link), so a 2D LiDAR's row of stems occupies every band as a 3D LiDAR's view of a
//! plant would; a 3D scan's points go in as they are. base_link → LiDAR frame is the inverse of
//! the grid's `lidar_extrinsic`, which the builder then applies again.
//!
//! The grid settings are the node's: its defaults with the model's geometry adopted (what
//! `model_params::adopt_grid_policy` does when no parameter sets them).
use glam::{DQuat, DVec3, EulerRot};
use phantom_core::grid::{GridBuilder, GridSettings, Levelling};
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Time};
use phantom_policy::ModelContract;

use super::scan::LabelledScan;
use super::PerceptionError;

/// The node's grid settings for a model whose encoder states `contract`: the defaults, with
/// the model's resolution, size, origin and bands.
pub fn node_grid_settings(contract: &ModelContract) -> GridSettings {
    let mut s = GridSettings::default();
    // Metres as the model file states them (f32 text) as the f64 the settings hold, as the
    // node reads them.
    let metres = |x: f32| x.to_string().parse().unwrap_or(f64::from(x));
    if let Some(g) = contract.grid {
        s.resolution_m = metres(g.resolution_m);
        s.cells_x = g.cells_x;
        s.cells_y = g.cells_y;
    }
    if let Some(f) = &contract.grid_frame {
        s.origin_x_m = f.origin_x_m;
        s.origin_y_m = f.origin_y_m;
        s.height_bands_m = f.height_bands_m.clone();
    }
    s
}

/// Projects scans into one grid geometry.
#[derive(Debug)]
pub struct ScanProjector {
    builder: GridBuilder,
    /// base_link → LiDAR frame.
    base_to_lidar: (DQuat, DVec3),
    points: Vec<LivoxPoint>,
}

impl ScanProjector {
    /// A projector for the grid `settings` (refused with the bad field named).
    pub fn new(settings: GridSettings) -> Result<Self, PerceptionError> {
        let [r, p, y] = settings.lidar_extrinsic.rpy_rad;
        let q = DQuat::from_euler(EulerRot::ZYX, y, p, r);
        let t = DVec3::from_array(settings.lidar_extrinsic.translation_m);
        Ok(Self {
            builder: GridBuilder::new(settings)?,
            base_to_lidar: (q.conjugate(), t),
            points: Vec::new(),
        })
    }

    /// The grid settings.
    pub fn settings(&self) -> &GridSettings {
        self.builder.settings()
    }

    /// Floats of one observation (bands × cells_y × cells_x).
    pub fn obs_len(&self) -> usize {
        self.settings().cells_per_channel() * self.settings().height_bands_m.len()
    }

    /// The scan's cloud as the node would receive it (LiDAR frame).
    pub fn cloud_points(&mut self, scan: &LabelledScan) -> &[LivoxPoint] {
        let (q, t) = self.base_to_lidar;
        let mids: Vec<f64> = self
            .builder
            .settings()
            .height_bands_m
            .iter()
            .map(|[lo, hi]| 0.5 * (lo + hi))
            .collect();
        let to_lidar = |p: DVec3| {
            let l = q * (p - t);
            LivoxPoint {
                x: l.x as f32,
                y: l.y as f32,
                z: l.z as f32,
                intensity: 100.0,
                tag: 0,
                line: 0,
                timestamp: 0.0,
            }
        };
        self.points.clear();
        for &[x, y] in &scan.points_xy_m {
            for &z in &mids {
                self.points
                    .push(to_lidar(DVec3::new(f64::from(x), f64::from(y), z)));
            }
        }
        for &[x, y, z] in &scan.points_xyz_m {
            self.points.push(to_lidar(DVec3::new(
                f64::from(x),
                f64::from(y),
                f64::from(z),
            )));
        }
        &self.points
    }

    /// Writes the scan's observation (`[bands, cells_y, cells_x]`, occupancy 0–1) into `out`.
    pub fn project(&mut self, scan: &LabelledScan, out: &mut [f32]) -> Result<(), PerceptionError> {
        self.cloud_points(scan);
        let header = Header {
            stamp: Time::default(),
            frame_id: "livox_frame".into(),
        };
        let cloud = livox_cloud(header, &self.points);
        let grid = self
            .builder
            .build_from_cloud(&cloud, &Levelling::NONE, 0)
            .map_err(|e| PerceptionError::Rows {
                id: scan.id.clone(),
                reason: format!("its cloud makes no grid: {e}"),
            })?;
        grid.write_observation(out)
            .map_err(|e| PerceptionError::Rows {
                id: scan.id.clone(),
                reason: format!("observation: {e}"),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::scan::{RowLine, Split};

    #[test]
    fn a_planar_point_fills_its_cell_in_every_band() {
        let settings = crate::tasks::training_grid();
        let mut p = ScanProjector::new(settings.clone()).expect("valid");
        let line = RowLine {
            a_m: [0.0, 0.4],
            b_m: [1.0, 0.4],
        };
        let scan = LabelledScan {
            id: "t".into(),
            split: Split::Train,
            // (1.06, 0.44): ix = (1.06 + 1.5)/0.125 = 20.48 → 20, iy = 15.52 → 15. The one
            // at (0.1, 0.1) is inside the robot's body box in the lowest band only.
            points_xy_m: vec![[1.06, 0.44], [0.1, 0.1]],
            points_xyz_m: vec![[1.06, -0.44, 0.2]],
            left_row: line,
            right_row: line,
        };
        let mut obs = vec![0.0; p.obs_len()];
        p.project(&scan, &mut obs).expect("projects");
        let n = 24 * 24;
        let mut hot: Vec<usize> = (0..obs.len()).filter(|&i| obs[i] > 0.0).collect();
        hot.sort_unstable();
        let cell = |b: usize, ix: usize, iy: usize| b * n + iy * 24 + ix;
        let mut want = vec![
            cell(0, 20, 15),
            cell(1, 20, 15),
            cell(2, 20, 15),
            // (0.1, 0.1) → ix 12, iy 12: bands 1 and 2 (0.60 and 1.15 m are above the box).
            cell(1, 12, 12),
            cell(2, 12, 12),
            // The 3D point at z 0.2 m: band 0 only; y −0.44 → iy 8.
            cell(0, 20, 8),
        ];
        want.sort_unstable();
        assert_eq!(hot, want);
    }
}
