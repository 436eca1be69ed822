//! What the mission reads from the occupancy grid: where the row's stems are on either side
//! of the robot, how far ahead they reach, and whether one is too close to the body.
//!
//! Robot frame (the grid's: x forward, y left, m). The stems of the two rows bounding the
//! corridor lie in the strips `strip_m[0] ≤ |y| ≤ strip_m[1]`; the farthest occupied cell
//! in either strip is how far the rows reach ahead, and the row end is the strips free from
//! there to the grid's front edge.
//!
//! Two notions of "too close". Any occupied cell within the margin of the body
//! ([`StemView::too_close`]) is what the headland turn watches, where no row runs beside the
//! robot. In a row, the rows' fitted lines ([`StemView::row_clearance_m`]) are: canopy leaves
//! hang into the corridor and brush the robot's sides without harm, and beside the body the lidar
//! sees only what reaches above its lowest ray (the Mid-360's −7°), canopy height, where a leaf
//! and a stem fill the same cells. The line through a row's stems, fitted over the whole strip,
//! is where the stems are; a leaf tip moves it little.
use super::settings::StemViewSettings;
use crate::grid::BandGrid;

/// One grid's stems, as the mission's detectors read them.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct StemView {
    /// The largest x of a stem cell in either strip, m (`None`: no stems in the strips).
    pub farthest_ahead_m: Option<f64>,
    /// Stems in the left strip (y > 0).
    pub left: bool,
    /// Stems in the right strip (y < 0).
    pub right: bool,
    /// Cells with something in them within the margin of the body.
    pub too_close: u32,
    /// The smallest distance from the body's side to a fitted row line over the body's length,
    /// m (negative: the line crosses the body). `None` unless a side has 4 stem cells.
    pub row_clearance_m: Option<f64>,
    /// A fitted row line passes within the margin of the body: the robot is in a row's stems.
    pub rows_too_close: bool,
    /// The grid's front edge, m.
    pub front_m: f64,
    /// The rows' direction in the robot frame (atan of the least-squares slope of each
    /// strip's stems, weighted by their spread along x), rad: positive when the rows turn to
    /// the left ahead. `None` with fewer than 4 stem cells on each side that has any.
    pub row_heading_rad: Option<f64>,
    /// Where the corridor's centre line passes beside the robot (y at x = 0 midway between
    /// the two strips' fitted lines), m: positive when the centre is to the robot's left.
    /// `None` unless both sides have 4 stem cells.
    pub centre_offset_m: Option<f64>,
}

impl StemView {
    /// The view of `points` (occupied cell centres, robot frame, m) in a grid whose front
    /// edge is `front_m`.
    pub fn from_points(
        points: impl IntoIterator<Item = [f64; 2]>,
        front_m: f64,
        s: &StemViewSettings,
    ) -> Self {
        let mut v = Self {
            front_m,
            ..Self::default()
        };
        let (hx, hy) = (
            s.half_extent_m[0] + s.margin_m,
            s.half_extent_m[1] + s.margin_m,
        );
        // Per side: n, Σx, Σy, Σxx, Σxy.
        let mut sums = [[0.0f64; 5]; 2];
        for [x, y] in points {
            if x.abs() <= hx && y.abs() <= hy {
                v.too_close += 1;
            }
            if (s.strip_m[0]..=s.strip_m[1]).contains(&y.abs()) {
                let side = usize::from(y > 0.0);
                if y > 0.0 {
                    v.left = true;
                } else {
                    v.right = true;
                }
                v.farthest_ahead_m = Some(v.farthest_ahead_m.map_or(x, |f: f64| f.max(x)));
                let a = &mut sums[side];
                a[0] += 1.0;
                a[1] += x;
                a[2] += y;
                a[3] += x * x;
                a[4] += x * y;
            }
        }
        let (mut num, mut den) = (0.0, 0.0);
        for a in sums.iter().filter(|a| a[0] >= 4.0) {
            let sxx = a[3] - a[1] * a[1] / a[0];
            let sxy = a[4] - a[1] * a[2] / a[0];
            num += sxy;
            den += sxx;
        }
        if den > 1e-6 && num.is_finite() {
            let slope = num / den;
            v.row_heading_rad = Some(slope.atan());
            // Each side's line with the common slope, at x = 0: ȳ − b·x̄.
            let at0 = |a: &[f64; 5]| (a[2] - slope * a[1]) / a[0];
            if sums.iter().all(|a| a[0] >= 4.0) {
                v.centre_offset_m = Some(0.5 * (at0(&sums[0]) + at0(&sums[1])));
            }
            // A line is straight: its nearest point to the body's side is at the body's front
            // or back. Side 1 is the left (y > 0), side 0 the right.
            let [half_x, half_y] = s.half_extent_m;
            for (side, a) in sums.iter().enumerate().filter(|(_, a)| a[0] >= 4.0) {
                let sign = if side == 1 { 1.0 } else { -1.0 };
                let c = at0(a);
                let gap = [-half_x, half_x]
                    .map(|x| sign * (c + slope * x) - half_y)
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                v.row_clearance_m = Some(v.row_clearance_m.map_or(gap, |g: f64| g.min(gap)));
            }
            v.rows_too_close = v.row_clearance_m.is_some_and(|g| g < s.margin_m);
        }
        v
    }

    /// The view of a grid (cells with `min_hits` in any band).
    pub fn from_grid(grid: &BandGrid, s: &StemViewSettings) -> Self {
        Self::from_points(grid.occupied_centres(s.min_hits), grid.front_m(), s)
    }

    /// Stems on at least one side.
    pub fn any_row(&self) -> bool {
        self.left || self.right
    }

    /// The strips' free distance ahead of the farthest stem, up to the grid's front edge, m
    /// (`None`: no stems in the strips at all).
    pub fn free_ahead_m(&self) -> Option<f64> {
        self.farthest_ahead_m.map(|f| self.front_m - f)
    }
}

/// Test views: both rows beside the robot, reaching `ahead_m`, the grid's front at 1.5 m.
#[cfg(test)]
pub(crate) fn rows_reaching(ahead_m: f64) -> StemView {
    StemView {
        farthest_ahead_m: Some(ahead_m),
        left: true,
        right: true,
        front_m: 1.5,
        ..StemView::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{GridBuilder, GridSettings, Levelling};

    #[test]
    fn the_view_reads_both_rows_their_reach_and_a_close_stem() {
        let s = StemViewSettings::default();
        // Rows at ±0.38 m up to 0.4 m ahead, and one stem 0.2 m to the right of the body.
        let mut pts: Vec<[f64; 2]> = (-10..=4)
            .flat_map(|i| [[0.1 * f64::from(i), 0.38], [0.1 * f64::from(i), -0.38]])
            .collect();
        let v = StemView::from_points(pts.clone(), 1.5, &s);
        assert!(v.left && v.right && v.too_close == 0);
        assert!((v.free_ahead_m().expect("stems") - 1.1).abs() < 1e-9);
        pts.push([0.1, -0.2]);
        assert_eq!(StemView::from_points(pts, 1.5, &s).too_close, 1);
        // Rows seen turned by 0.2 rad (the robot 0.2 rad to the right of them).
        let turned: Vec<[f64; 2]> = (-10..=10)
            .flat_map(|i| {
                let x = 0.1 * f64::from(i);
                let t = 0.2f64.tan();
                [[x, 0.38 + t * x], [x, -0.38 + t * x]]
            })
            .collect();
        let v = StemView::from_points(turned, 1.5, &s);
        assert!(
            (v.row_heading_rad.expect("fitted") - 0.2).abs() < 1e-9,
            "{v:?}"
        );
        assert!(v.centre_offset_m.expect("both sides").abs() < 1e-9);
        // 0.1 m to the left of the centre line: the centre is 0.1 m to the right.
        let off: Vec<[f64; 2]> = (-10..=10)
            .flat_map(|i| [[0.1 * f64::from(i), 0.28], [0.1 * f64::from(i), -0.48]])
            .collect();
        let v = StemView::from_points(off, 1.5, &s);
        assert!(
            (v.centre_offset_m.expect("both sides") + 0.1).abs() < 1e-9,
            "{v:?}"
        );
        // Only the far rows (±1.14 m): no row here.
        let v = StemView::from_points([[0.0, 1.14], [0.0, -1.14]], 1.5, &s);
        assert!(!v.any_row() && v.free_ahead_m().is_none());
    }

    #[test]
    fn a_grids_cells_give_the_same_view_as_their_points() {
        let g = GridSettings {
            resolution_m: 0.125,
            cells_x: 24,
            cells_y: 24,
            origin_x_m: -1.5,
            origin_y_m: -1.5,
            ..GridSettings::default()
        };
        let mut b = GridBuilder::new(g).expect("grid");
        // Lidar frame: 0.45 m above ground; points at stem height (z 0.2 m above ground).
        let grid = b.build_from_points(
            [[0.3f32, 0.4, -0.25], [0.9, -0.4, -0.25]],
            &Levelling::NONE,
            0,
        );
        let v = StemView::from_grid(grid, &StemViewSettings::default());
        assert!(v.left && v.right, "{v:?}");
        // The cell of x = 0.9 spans 0.875..1.0: centre 0.9375; the front edge at 1.5.
        assert!((v.farthest_ahead_m.expect("stems") - 0.9375).abs() < 1e-9);
        assert!((v.front_m - 1.5).abs() < 1e-12);
    }

    #[test]
    fn leaves_beside_the_body_are_not_the_row_but_a_row_line_at_the_body_is() {
        let s = StemViewSettings::default();
        let row = |y: f64| (-12..=12).map(move |i| [0.1 * f64::from(i), y]);
        // Rows at ±0.38 m (0.205 m from the body's sides), and three leaf tips 3 cm from it.
        let mut pts: Vec<[f64; 2]> = row(0.38).chain(row(-0.38)).collect();
        pts.extend([[0.0, 0.2], [0.1, 0.2], [-0.2, -0.2]]);
        let v = StemView::from_points(pts, 1.5, &s);
        assert!(v.too_close > 0, "{v:?}");
        assert!(!v.rows_too_close, "{v:?}");
        assert!(
            (v.row_clearance_m.expect("fitted") - 0.19).abs() < 0.02,
            "{v:?}"
        );
        // Drifted left until the left row is 0.21 m from the centre: 3.5 cm from the body.
        let v = StemView::from_points(row(0.21).chain(row(-0.55)), 1.5, &s);
        assert!(v.rows_too_close, "{v:?}");
        assert!(
            (v.row_clearance_m.expect("fitted") - 0.035).abs() < 1e-9,
            "{v:?}"
        );
        // Turned 0.6 rad to the left, centred: each row's line reaches a corner of the body.
        let t = 0.6f64.tan();
        let turned = (-4..=4).flat_map(|i| {
            let x = 0.1 * f64::from(i);
            [[x, 0.38 - t * x], [x, -0.38 - t * x]]
        });
        let v = StemView::from_points(turned, 1.5, &s);
        let front_gap = 0.38 - t * 0.255 - 0.175;
        assert!(
            (v.row_clearance_m.expect("fitted") - front_gap).abs() < 1e-9,
            "{v:?}"
        );
        assert!(v.rows_too_close, "{v:?}");
    }
}
