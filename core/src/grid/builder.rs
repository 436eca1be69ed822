//! Builds a [`BandGrid`] from one scan, whichever way the points arrive.
//!
//! Per point, in order: drop non-finite and exactly-zero points; drop returns outside
//! `[min_range_m, max_range_m]` from the sensor; move to base_link (`p_b = R_e·p + t_e`); drop
//! points in the self-filter box; level (`p_g = R_l·p_b`); find the cell of (x, y); count the
//! point in every height band holding z. The transforms are built once per scan (extrinsic at
//! construction, levelling per scan), so the per-point work is one affine transform, one 3×3
//! product and a few compares, in f32 SIMD (`glam`).
//!
//! Live clouds ([`GridBuilder::build_from_cloud`]) and the simulator's plain points
//! ([`GridBuilder::build_from_points`]) run the same per-point function, so a simulated scan
//! takes exactly the path a real one takes.
use glam::{Affine3A, EulerRot, Mat3A, Quat, Vec3, Vec3A};
use phantom_msgs::point_cloud::XyzReader;
use phantom_msgs::{PointCloud2, Quaternion};

use super::band_grid::BandGrid;
use super::error::GridError;
use super::levelling::Levelling;
use super::settings::{GridSettings, MAX_HEIGHT_BANDS};
use crate::settings_error::SettingsError;

/// The per-scan constants of the per-point function, in f32.
#[derive(Debug, Clone, Copy)]
struct Kernel {
    lidar_to_base: Affine3A,
    levelling: Mat3A,
    min_range2_m2: f32,
    max_range2_m2: f32,
    self_filter: bool,
    box_min_m: Vec3A,
    box_max_m: Vec3A,
    origin_x_m: f32,
    origin_y_m: f32,
    inv_resolution_per_m: f32,
    cells_x_f: f32,
    cells_y_f: f32,
    cells_x: usize,
    cells_per_channel: usize,
    bands: [[f32; 2]; MAX_HEIGHT_BANDS],
    band_count: usize,
}

impl Kernel {
    fn new(s: &GridSettings) -> Self {
        let [r, p, y] = s.lidar_extrinsic.rpy_rad;
        let [tx, ty, tz] = s.lidar_extrinsic.translation_m;
        let rotation = Quat::from_euler(EulerRot::ZYX, y as f32, p as f32, r as f32);
        let b = &s.self_filter;
        let mut bands = [[0f32; 2]; MAX_HEIGHT_BANDS];
        for (dst, src) in bands.iter_mut().zip(&s.height_bands_m) {
            *dst = [src[0] as f32, src[1] as f32];
        }
        Self {
            lidar_to_base: Affine3A::from_rotation_translation(
                rotation,
                Vec3::new(tx as f32, ty as f32, tz as f32),
            ),
            levelling: Mat3A::IDENTITY,
            min_range2_m2: (s.min_range_m * s.min_range_m) as f32,
            max_range2_m2: (s.max_range_m * s.max_range_m) as f32,
            self_filter: b.enabled,
            box_min_m: Vec3A::new(b.x_min_m as f32, b.y_min_m as f32, b.z_min_m as f32),
            box_max_m: Vec3A::new(b.x_max_m as f32, b.y_max_m as f32, b.z_max_m as f32),
            origin_x_m: s.origin_x_m as f32,
            origin_y_m: s.origin_y_m as f32,
            inv_resolution_per_m: (1.0 / s.resolution_m) as f32,
            cells_x_f: s.cells_x as f32,
            cells_y_f: s.cells_y as f32,
            cells_x: s.cells_x as usize,
            cells_per_channel: s.cells_per_channel(),
            bands,
            band_count: s.height_bands_m.len(),
        }
    }
}

/// The one per-point function both input paths call.
#[inline(always)]
fn insert_point(k: &Kernel, grid: &mut BandGrid, [x, y, z]: [f32; 3]) {
    let st = &mut grid.stats;
    st.points_in += 1;
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        st.non_finite += 1;
        return;
    }
    if x == 0.0 && y == 0.0 && z == 0.0 {
        st.zero += 1;
        return;
    }
    let p = Vec3A::new(x, y, z);
    let r2 = p.length_squared();
    if r2 < k.min_range2_m2 || r2 > k.max_range2_m2 {
        st.out_of_range += 1;
        return;
    }
    let p_base = k.lidar_to_base.transform_point3a(p);
    if k.self_filter && p_base.cmpge(k.box_min_m).all() && p_base.cmple(k.box_max_m).all() {
        st.self_filtered += 1;
        return;
    }
    let g = k.levelling * p_base;
    let fx = (g.x - k.origin_x_m) * k.inv_resolution_per_m;
    let fy = (g.y - k.origin_y_m) * k.inv_resolution_per_m;
    if !(fx >= 0.0 && fy >= 0.0 && fx < k.cells_x_f && fy < k.cells_y_f) {
        st.outside_grid += 1;
        return;
    }
    // In range and non-negative, so the casts truncate to the cell index.
    let cell = fy as usize * k.cells_x + fx as usize;
    let mut hit = false;
    for (b, [lo, hi]) in k.bands[..k.band_count].iter().enumerate() {
        if g.z >= *lo && g.z < *hi {
            let c = &mut grid.counts[b * k.cells_per_channel + cell];
            *c = c.saturating_add(1);
            hit = true;
        }
    }
    if hit {
        grid.stats.inserted += 1;
    } else {
        grid.stats.outside_bands += 1;
    }
}

/// Builds the robot-centric multi-band grid, reusing its buffers scan after scan.
#[derive(Debug, Clone)]
pub struct GridBuilder {
    settings: GridSettings,
    kernel: Kernel,
    grid: BandGrid,
}

impl GridBuilder {
    /// A builder for `settings`, refused with the bad field named if they do not validate.
    pub fn new(settings: GridSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        Ok(Self {
            kernel: Kernel::new(&settings),
            grid: BandGrid::new(&settings),
            settings,
        })
    }

    /// The settings the builder runs with.
    pub fn settings(&self) -> &GridSettings {
        &self.settings
    }

    /// The grid of the last build.
    pub fn grid(&self) -> &BandGrid {
        &self.grid
    }

    /// Levelling from an IMU orientation, undoing the configured IMU mount.
    pub fn levelling_from_imu(&self, orientation: &Quaternion) -> Result<Levelling, GridError> {
        Levelling::from_imu(orientation, self.settings.imu_mount_rpy_rad)
    }

    /// Starts a scan: clears the grid, stamps it `stamp_ns`, fixes the levelling. Follow
    /// with any number of [`Self::insert_points`] / [`Self::insert_cloud`].
    pub fn begin(&mut self, levelling: &Levelling, stamp_ns: u64) {
        self.kernel.levelling = levelling.rotation();
        self.grid.clear(stamp_ns);
    }

    /// Adds points in the lidar frame (m) to the current scan.
    pub fn insert_points(&mut self, points: impl IntoIterator<Item = [f32; 3]>) {
        let k = &self.kernel;
        let grid = &mut self.grid;
        for p in points {
            insert_point(k, grid, p);
        }
    }

    /// Adds a cloud's points to the current scan. A cloud whose layout is unusable adds
    /// nothing and says why.
    pub fn insert_cloud(&mut self, cloud: &PointCloud2) -> Result<(), GridError> {
        let view = cloud.view()?;
        self.insert_xyz(&view.xyz()?);
        Ok(())
    }

    fn insert_xyz(&mut self, xyz: &XyzReader<'_>) {
        let k = &self.kernel;
        let grid = &mut self.grid;
        xyz.for_each(|p| insert_point(k, grid, p));
    }

    /// Clears and builds the grid from one cloud. The cloud is checked before the grid is
    /// touched, so on error the previous grid is left as it was.
    pub fn build_from_cloud(
        &mut self,
        cloud: &PointCloud2,
        levelling: &Levelling,
        stamp_ns: u64,
    ) -> Result<&BandGrid, GridError> {
        let view = cloud.view()?;
        let xyz = view.xyz()?;
        self.begin(levelling, stamp_ns);
        self.insert_xyz(&xyz);
        Ok(&self.grid)
    }

    /// Clears and builds the grid from plain points in the lidar frame (the simulator's
    /// lidar emulation).
    pub fn build_from_points(
        &mut self,
        points: impl IntoIterator<Item = [f32; 3]>,
        levelling: &Levelling,
        stamp_ns: u64,
    ) -> &BandGrid {
        self.begin(levelling, stamp_ns);
        self.insert_points(points);
        &self.grid
    }
}
