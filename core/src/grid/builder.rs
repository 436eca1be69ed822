//! Builds a [`BandGrid`] from one scan, whichever way the points arrive.
//!
//! Per point, in order: drop non-finite and exactly-zero points; drop returns outside
//! `[min_range_m, max_range_m]` from the sensor; move to base_link (`p_b = R_e·p + t_e`); drop
//! points in the self-filter box; level (`p_g = R_l·p_b`); find the cell of (x, y); count the
//! point in every height band holding z. The transforms are built once per scan (extrinsic at
//! construction as a `glam` `Affine3A`, levelling per scan as a `Mat3A`, and their product
//! `L·R_e`, `L·t_e`), so the per-point work is two 3×3 products and a few compares in f32, over
//! batches of points laid out for the compiler to vectorize.
//!
//! Live clouds ([`GridBuilder::build_from_cloud`]) and the simulator's plain points
//! ([`GridBuilder::build_from_points`]) run the same per-point function, so a simulated scan
//! takes exactly the path a real one takes.
use glam::{Affine3A, EulerRot, Mat3A, Quat, Vec3, Vec3A};
use phantom_msgs::point_cloud::XyzReader;
use phantom_msgs::{PointCloud2, Quaternion};

use super::band_grid::{BandGrid, BuildStats};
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

/// Points gathered before the per-point function runs over them. Decoding a cloud point
/// (three unaligned reads) and classifying it are kept in separate tight loops: called from
/// inside the cloud's per-point callback, the classification was not inlined and cost a
/// function call and memory-held counters per point.
const BATCH_POINTS: usize = 256;

#[derive(Debug)]
struct Batch {
    points: [[f32; 3]; BATCH_POINTS],
    len: usize,
}

impl Batch {
    fn new() -> Self {
        Self {
            points: [[0.0; 3]; BATCH_POINTS],
            len: 0,
        }
    }

    /// Adds `p`; true when the batch is now full.
    #[inline(always)]
    fn push(&mut self, p: [f32; 3]) -> bool {
        if let Some(slot) = self.points.get_mut(self.len) {
            *slot = p;
            self.len += 1;
        }
        self.len == BATCH_POINTS
    }

    fn filled(&self) -> &[[f32; 3]] {
        &self.points[..self.len]
    }
}

/// Marks a point that is not counted, in [`classify`]'s cell output.
const NO_CELL: u32 = u32::MAX;

/// The per-point function both input paths call, over a batch: first every test for every
/// point, branch-free so the compiler vectorizes it (returns mix blind-zone, body, far and
/// near points in no predictable order; a branch per test mispredicts), then the counting of
/// the few points that land in the grid.
///
/// `cells[i]` gets the cell of point `i` or [`NO_CELL`], `zs[i]` its grid-frame height.
/// (On the 2-core x86-64 dev machine, 20k points: 168 µs as one branchy function called per
/// point from the cloud's callback, 147 µs as this batched pass; `benches/grid.rs`.)
#[inline(always)]
fn classify(
    k: &Kernel,
    points: &[[f32; 3]],
    cells: &mut [u32; BATCH_POINTS],
    zs: &mut [f32; BATCH_POINTS],
    st: &mut BuildStats,
) {
    let e = &k.lidar_to_base;
    let (ex, ey, ez, et) = (
        e.matrix3.x_axis,
        e.matrix3.y_axis,
        e.matrix3.z_axis,
        e.translation,
    );
    // Grid frame in one step: g = L·(R_e·p + t_e) = (L·R_e)·p + L·t_e.
    let m = k.levelling * e.matrix3;
    let mt = k.levelling * et;
    let (mx, my, mz) = (m.x_axis, m.y_axis, m.z_axis);
    let (bmin, bmax) = (k.box_min_m, k.box_max_m);
    let (mut non_finite, mut zero, mut out_of_range, mut self_filtered, mut outside_grid) =
        (0u32, 0u32, 0u32, 0u32, 0u32);
    for ((&[x, y, z], cell), gz_out) in points.iter().zip(cells.iter_mut()).zip(zs.iter_mut()) {
        let finite = x.is_finite() & y.is_finite() & z.is_finite();
        let is_zero = (x == 0.0) & (y == 0.0) & (z == 0.0);
        let r2 = x * x + y * y + z * z;
        let in_range = (r2 >= k.min_range2_m2) & (r2 <= k.max_range2_m2);
        let bx = ex.x * x + ey.x * y + ez.x * z + et.x;
        let by = ex.y * x + ey.y * y + ez.y * z + et.y;
        let bz = ex.z * x + ey.z * y + ez.z * z + et.z;
        let in_box = k.self_filter
            & (bx >= bmin.x)
            & (bx <= bmax.x)
            & (by >= bmin.y)
            & (by <= bmax.y)
            & (bz >= bmin.z)
            & (bz <= bmax.z);
        let gx = mx.x * x + my.x * y + mz.x * z + mt.x;
        let gy = mx.y * x + my.y * y + mz.y * z + mt.y;
        let gz = mx.z * x + my.z * y + mz.z * z + mt.z;
        let fx = (gx - k.origin_x_m) * k.inv_resolution_per_m;
        let fy = (gy - k.origin_y_m) * k.inv_resolution_per_m;
        // NaN fails every comparison, so a NaN coordinate is never "in" anything.
        let in_grid = (fx >= 0.0) & (fy >= 0.0) & (fx < k.cells_x_f) & (fy < k.cells_y_f);

        let kept = finite & !is_zero;
        let ranged = kept & in_range;
        let body_free = ranged & !in_box;
        non_finite += u32::from(!finite);
        zero += u32::from(finite & is_zero);
        out_of_range += u32::from(kept & !in_range);
        self_filtered += u32::from(ranged & in_box);
        outside_grid += u32::from(body_free & !in_grid);
        // Saturating casts: whatever fx, fy are, the index is computed without UB and used
        // only when in_grid says fx, fy are in range.
        let c = (fy as u32)
            .wrapping_mul(k.cells_x as u32)
            .wrapping_add(fx as u32);
        *cell = if body_free & in_grid { c } else { NO_CELL };
        *gz_out = gz;
    }
    st.points_in += points.len() as u64;
    st.non_finite += u64::from(non_finite);
    st.zero += u64::from(zero);
    st.out_of_range += u64::from(out_of_range);
    st.self_filtered += u64::from(self_filtered);
    st.outside_grid += u64::from(outside_grid);
}

/// Counts the classified points of a batch in their bands.
#[inline(always)]
fn count(k: &Kernel, cells: &[u32], zs: &[f32], counts: &mut [u16], st: &mut BuildStats) {
    for (&cell, &z) in cells.iter().zip(zs) {
        if cell == NO_CELL {
            continue;
        }
        let cell = cell as usize;
        let mut hit = false;
        for (b, [lo, hi]) in k.bands[..k.band_count].iter().enumerate() {
            let in_band = (z >= *lo) & (z < *hi);
            if let Some(c) = counts.get_mut(b * k.cells_per_channel + cell) {
                *c = c.saturating_add(u16::from(in_band));
            }
            hit |= in_band;
        }
        st.inserted += u64::from(hit);
        st.outside_bands += u64::from(!hit);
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
        let mut batch = Batch::new();
        for p in points {
            if batch.push(p) {
                self.insert_batch(&batch.points);
                batch.len = 0;
            }
        }
        self.insert_batch(batch.filled());
    }

    /// Adds a cloud's points to the current scan. A cloud whose layout is unusable adds
    /// nothing and says why.
    pub fn insert_cloud(&mut self, cloud: &PointCloud2) -> Result<(), GridError> {
        let view = cloud.view()?;
        self.insert_xyz(&view.xyz()?);
        Ok(())
    }

    fn insert_xyz(&mut self, xyz: &XyzReader<'_>) {
        let mut batch = Batch::new();
        xyz.for_each(|p| {
            if batch.push(p) {
                self.insert_batch(&batch.points);
                batch.len = 0;
            }
        });
        self.insert_batch(batch.filled());
    }

    /// Runs the per-point function over a batch, with the counters in locals.
    fn insert_batch(&mut self, points: &[[f32; 3]]) {
        let points = &points[..points.len().min(BATCH_POINTS)];
        let mut cells = [NO_CELL; BATCH_POINTS];
        let mut zs = [0f32; BATCH_POINTS];
        let mut st = self.grid.stats;
        classify(&self.kernel, points, &mut cells, &mut zs, &mut st);
        let n = points.len();
        count(
            &self.kernel,
            &cells[..n],
            &zs[..n],
            &mut self.grid.counts,
            &mut st,
        );
        self.grid.stats = st;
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
