//! Geometry and filtering settings of the occupancy grid.
//!
//! Loaded from the node's params YAML (`#[serde(default)]`: a partial file keeps the defaults
//! below for every field it omits). The grid's geometry is part of a model's contract (the
//! policy was trained on a given resolution, size and band list), so these are start-up-only
//! settings.
use serde::{Deserialize, Serialize};

use crate::settings_error::{finite, positive_finite, SettingsError};

/// Largest side accepted, cells: keeps `cells_x × cells_y × bands` far from overflow and a
/// grid that a 1 GB Raspberry Pi can hold many copies of.
pub const MAX_CELLS_PER_SIDE: u32 = 4096;

/// Most height bands accepted; every point is tested against each band.
pub const MAX_HEIGHT_BANDS: usize = 16;

/// Grid settings. Frames: points arrive in the lidar frame, are moved to `base_link` by
/// [`Extrinsic`], self-filtered there, then levelled (roll and pitch removed using the IMU,
/// yaw kept) into the grid frame, whose origin and heading are `base_link`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridSettings {
    /// Cell side, m. Default 0.05 (a soybean stem is ~1 cm; a 0.76 m row gap spans ~15 cells).
    pub resolution_m: f64,
    /// Cells along x (forward). Default 64 (3.2 m).
    pub cells_x: u32,
    /// Cells along y (left). Default 64 (3.2 m).
    pub cells_y: u32,
    /// x of the grid's corner (the outer edge of cell (0, 0)) in the levelled base_link frame,
    /// m. Default -1.6: the robot at the centre.
    pub origin_x_m: f64,
    /// y of the grid's corner, m. Default -1.6.
    pub origin_y_m: f64,
    /// Returns nearer the sensor than this, measured in the lidar frame, are dropped: the
    /// Mid-360's blind zone (0.1 m) and returns from the mount itself. Default 0.15 m.
    pub min_range_m: f64,
    /// Returns farther than this from the sensor are dropped. Default 10 m: beyond the grid
    /// anyway, and cheap to reject before the transform.
    pub max_range_m: f64,
    /// Height bands `[z_min_m, z_max_m)` in the levelled base_link frame, one grid channel
    /// each, in order. Bands may overlap (a point then counts in each) or leave gaps (points
    /// there count in none). Default: ground clutter excluded below 0.10 m, then stems
    /// [0.10, 0.40), canopy [0.40, 0.80), tall canopy [0.80, 1.50).
    pub height_bands_m: Vec<[f64; 2]>,
    /// Pose of the lidar in base_link.
    pub lidar_extrinsic: Extrinsic,
    /// Orientation of the IMU frame in base_link (roll, pitch, yaw, rad; URDF convention
    /// R = Rz(yaw)·Ry(pitch)·Rx(roll)). Default zeros: the BNO055 mounted aligned with the body.
    pub imu_mount_rpy_rad: [f64; 3],
    /// The robot's own body in base_link; returns inside are dropped.
    pub self_filter: BoxFilter,
    /// Hits at which a cell counts as fully occupied in the exported occupancy (0..100) and
    /// the observation tensor (0..1). Default 1: binary occupancy, the one thing a 2D
    /// simulated lidar reproduces faithfully (it does not reproduce return density).
    pub hits_saturation: u16,
    /// `header.frame_id` of the exported `nav_msgs/OccupancyGrid`. Default `base_link`
    /// (strictly the levelled base_link; the difference is the robot's roll and pitch).
    pub frame_id: String,
}

impl Default for GridSettings {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            cells_x: 64,
            cells_y: 64,
            origin_x_m: -1.6,
            origin_y_m: -1.6,
            min_range_m: 0.15,
            max_range_m: 10.0,
            height_bands_m: vec![[0.10, 0.40], [0.40, 0.80], [0.80, 1.50]],
            lidar_extrinsic: Extrinsic::default(),
            imu_mount_rpy_rad: [0.0; 3],
            self_filter: BoxFilter::default(),
            hits_saturation: 1,
            frame_id: "base_link".to_owned(),
        }
    }
}

/// A rigid transform child → parent: translation, then roll/pitch/yaw (URDF convention,
/// R = Rz(yaw)·Ry(pitch)·Rx(roll)), so `p_parent = R·p_child + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Extrinsic {
    /// Origin of the child frame in the parent, m. Default for the lidar: [0.0, 0.0, 0.45],
    /// the Mid-360 on the top plate above the centre of the TerraSentia; measure it on the
    /// robot.
    pub translation_m: [f64; 3],
    /// Roll, pitch, yaw of the child frame in the parent, rad. Default zeros.
    pub rpy_rad: [f64; 3],
}

impl Default for Extrinsic {
    fn default() -> Self {
        Self {
            translation_m: [0.0, 0.0, 0.45],
            rpy_rad: [0.0; 3],
        }
    }
}

/// An axis-aligned box in base_link, bounds inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxFilter {
    /// Whether to drop the points inside. Default true.
    pub enabled: bool,
    /// Rear bound, m. Default -0.30 (TerraSentia is ~0.51 m long; 0.045 m margin).
    pub x_min_m: f64,
    /// Front bound, m. Default 0.30.
    pub x_max_m: f64,
    /// Right bound, m. Default -0.20 (~0.35 m wide; 0.025 m margin).
    pub y_min_m: f64,
    /// Left bound, m. Default 0.20.
    pub y_max_m: f64,
    /// Lower bound, m. Default -0.10 (wheels below base_link on rough soil).
    pub z_min_m: f64,
    /// Upper bound, m. Default 0.55 (the lidar mount).
    pub z_max_m: f64,
}

impl Default for BoxFilter {
    fn default() -> Self {
        Self {
            enabled: true,
            x_min_m: -0.30,
            x_max_m: 0.30,
            y_min_m: -0.20,
            y_max_m: 0.20,
            z_min_m: -0.10,
            z_max_m: 0.55,
        }
    }
}

impl GridSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("resolution_m", self.resolution_m)?;
        for (name, cells) in [("cells_x", self.cells_x), ("cells_y", self.cells_y)] {
            if cells == 0 || cells > MAX_CELLS_PER_SIDE {
                return Err(SettingsError::new(
                    name,
                    format!("must be in 1..={MAX_CELLS_PER_SIDE}, found {cells}"),
                ));
            }
        }
        finite("origin_x_m", self.origin_x_m)?;
        finite("origin_y_m", self.origin_y_m)?;
        if !(self.min_range_m.is_finite() && self.min_range_m >= 0.0) {
            return Err(SettingsError::new(
                "min_range_m",
                format!("must be finite and >= 0, found {}", self.min_range_m),
            ));
        }
        positive_finite("max_range_m", self.max_range_m)?;
        if self.max_range_m <= self.min_range_m {
            return Err(SettingsError::new(
                "max_range_m",
                format!(
                    "must be > min_range_m ({}), found {}",
                    self.min_range_m, self.max_range_m
                ),
            ));
        }
        if self.height_bands_m.is_empty() || self.height_bands_m.len() > MAX_HEIGHT_BANDS {
            return Err(SettingsError::new(
                "height_bands_m",
                format!(
                    "must hold 1..={MAX_HEIGHT_BANDS} bands, found {}",
                    self.height_bands_m.len()
                ),
            ));
        }
        for (i, [lo, hi]) in self.height_bands_m.iter().copied().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(SettingsError::new(
                    format!("height_bands_m[{i}]"),
                    format!("must be finite [z_min, z_max] with z_min < z_max, found [{lo}, {hi}]"),
                ));
            }
        }
        for (i, v) in self.lidar_extrinsic.translation_m.iter().enumerate() {
            finite(&format!("lidar_extrinsic.translation_m[{i}]"), *v)?;
        }
        for (i, v) in self.lidar_extrinsic.rpy_rad.iter().enumerate() {
            finite(&format!("lidar_extrinsic.rpy_rad[{i}]"), *v)?;
        }
        for (i, v) in self.imu_mount_rpy_rad.iter().enumerate() {
            finite(&format!("imu_mount_rpy_rad[{i}]"), *v)?;
        }
        let b = &self.self_filter;
        for (axis, lo, hi) in [
            ("x", b.x_min_m, b.x_max_m),
            ("y", b.y_min_m, b.y_max_m),
            ("z", b.z_min_m, b.z_max_m),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                let bound = if hi.is_finite() { "min" } else { "max" };
                return Err(SettingsError::new(
                    format!("self_filter.{axis}_{bound}_m"),
                    format!("bounds must be finite with min <= max, found [{lo}, {hi}]"),
                ));
            }
        }
        if self.hits_saturation == 0 {
            return Err(SettingsError::new(
                "hits_saturation",
                "must be >= 1, found 0",
            ));
        }
        Ok(())
    }

    /// Cells in one channel.
    pub fn cells_per_channel(&self) -> usize {
        self.cells_x as usize * self.cells_y as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(GridSettings::default().validate(), Ok(()));
    }

    #[test]
    fn partial_yaml_keeps_defaults() {
        let s: GridSettings =
            serde_json::from_str(r#"{"resolution_m": 0.1, "self_filter": {"x_max_m": 0.4}}"#)
                .expect("valid settings");
        assert_eq!(s.resolution_m, 0.1);
        assert_eq!(s.self_filter.x_max_m, 0.4);
        assert_eq!(s.self_filter.x_min_m, BoxFilter::default().x_min_m);
        assert_eq!(s.cells_x, 64);
    }

    #[test]
    fn unknown_field_is_rejected() {
        let r: Result<GridSettings, _> = serde_json::from_str(r#"{"resolution": 0.1}"#);
        assert!(r.is_err());
    }

    #[test]
    fn validate_names_the_bad_field() {
        let bad = |f: fn(&mut GridSettings)| {
            let mut s = GridSettings::default();
            f(&mut s);
            s.validate().map_err(|e| e.field)
        };
        assert_eq!(bad(|s| s.resolution_m = 0.0), Err("resolution_m".into()));
        assert_eq!(bad(|s| s.cells_y = 0), Err("cells_y".into()));
        assert_eq!(bad(|s| s.max_range_m = 0.1), Err("max_range_m".into()));
        assert_eq!(
            bad(|s| s.height_bands_m[1] = [0.9, 0.5]),
            Err("height_bands_m[1]".into())
        );
        assert_eq!(
            bad(|s| s.lidar_extrinsic.rpy_rad[2] = f64::NAN),
            Err("lidar_extrinsic.rpy_rad[2]".into())
        );
        assert_eq!(
            bad(|s| s.self_filter.z_min_m = 1.0),
            Err("self_filter.z_min_m".into())
        );
        assert_eq!(
            bad(|s| s.hits_saturation = 0),
            Err("hits_saturation".into())
        );
    }
}
