//! A uniform grid over the circles, so a footprint or a scan tests only the circles near it.
//!
//! Two layouts over the same cells, both compressed rows:
//! - by overlap: `starts[cell]..starts[cell + 1]` indexes `items`, the circles whose bounding
//!   box overlaps that cell (a circle may be listed in several cells), for box queries;
//! - by centre: `centre_starts` indexes [`CircleColumns`], each circle once, in the cell of its
//!   centre. Cells are numbered row by row, so the cells of one grid row that a disc covers are
//!   one contiguous run of columns: a disc query hands out a few long runs, not many short
//!   cells, and the caller loops over plain arrays.
use super::circle::Circle;

/// Circles as parallel columns (struct of arrays), all of one length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleColumns<'a> {
    /// Axis x, m.
    pub x_m: &'a [f64],
    /// Axis y, m.
    pub y_m: &'a [f64],
    /// Radius, m.
    pub radius_m: &'a [f64],
    /// Top height, m.
    pub height_m: &'a [f64],
}

impl CircleColumns<'_> {
    /// Number of circles.
    pub fn len(&self) -> usize {
        self.x_m.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.x_m.is_empty()
    }

    /// Circle `i` (`None` past the end).
    pub fn get(&self, i: usize) -> Option<Circle> {
        Some(Circle {
            x_m: *self.x_m.get(i)?,
            y_m: *self.y_m.get(i)?,
            radius_m: *self.radius_m.get(i)?,
            height_m: *self.height_m.get(i)?,
        })
    }
}

/// The by-centre layout: owned columns plus the per-cell starts.
#[derive(Debug, Clone, PartialEq, Default)]
struct ByCentre {
    starts: Vec<u32>,
    x_m: Vec<f64>,
    y_m: Vec<f64>,
    radius_m: Vec<f64>,
    height_m: Vec<f64>,
}

/// Circles bucketed into square cells.
#[derive(Debug, Clone, PartialEq)]
pub struct CircleIndex {
    circles: Vec<Circle>,
    min_x_m: f64,
    min_y_m: f64,
    cell_m: f64,
    inv_cell_per_m: f64,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    items: Vec<Circle>,
    by_centre: ByCentre,
    max_radius_m: f64,
}

impl CircleIndex {
    /// Buckets `circles` into cells of side `cell_m` (> 0; callers pass a validated value).
    pub fn new(circles: Vec<Circle>, cell_m: f64) -> Self {
        let cell_m = if cell_m.is_finite() && cell_m > 0.0 {
            cell_m
        } else {
            0.25
        };
        let (mut lo_x, mut lo_y, mut hi_x, mut hi_y) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (i, c) in circles.iter().enumerate() {
            let (ax, ay, bx, by) = (
                c.x_m - c.radius_m,
                c.y_m - c.radius_m,
                c.x_m + c.radius_m,
                c.y_m + c.radius_m,
            );
            if i == 0 {
                (lo_x, lo_y, hi_x, hi_y) = (ax, ay, bx, by);
            } else {
                (lo_x, lo_y, hi_x, hi_y) = (lo_x.min(ax), lo_y.min(ay), hi_x.max(bx), hi_y.max(by));
            }
        }
        let inv = 1.0 / cell_m;
        let nx = (((hi_x - lo_x) * inv).floor() as usize + 1).max(1);
        let ny = (((hi_y - lo_y) * inv).floor() as usize + 1).max(1);
        let cells_of = |c: &Circle| {
            let ix0 = (((c.x_m - c.radius_m - lo_x) * inv).floor() as usize).min(nx - 1);
            let ix1 = (((c.x_m + c.radius_m - lo_x) * inv).floor() as usize).min(nx - 1);
            let iy0 = (((c.y_m - c.radius_m - lo_y) * inv).floor() as usize).min(ny - 1);
            let iy1 = (((c.y_m + c.radius_m - lo_y) * inv).floor() as usize).min(ny - 1);
            (ix0, ix1, iy0, iy1)
        };
        let mut counts = vec![0u32; nx * ny + 1];
        for c in &circles {
            let (ix0, ix1, iy0, iy1) = cells_of(c);
            for iy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    counts[iy * nx + ix + 1] += 1;
                }
            }
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let starts = counts;
        let mut fill = starts.clone();
        let total = starts.last().copied().unwrap_or(0) as usize;
        let mut items = vec![
            Circle {
                x_m: 0.0,
                y_m: 0.0,
                radius_m: 0.0,
                height_m: 0.0
            };
            total
        ];
        for c in &circles {
            let (ix0, ix1, iy0, iy1) = cells_of(c);
            for iy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    let slot = &mut fill[iy * nx + ix];
                    items[*slot as usize] = *c;
                    *slot += 1;
                }
            }
        }
        let centre_cell = |c: &Circle| {
            let ix = (((c.x_m - lo_x) * inv).floor().max(0.0) as usize).min(nx - 1);
            let iy = (((c.y_m - lo_y) * inv).floor().max(0.0) as usize).min(ny - 1);
            iy * nx + ix
        };
        let mut centre_starts = vec![0u32; nx * ny + 1];
        for c in &circles {
            centre_starts[centre_cell(c) + 1] += 1;
        }
        for i in 1..centre_starts.len() {
            centre_starts[i] += centre_starts[i - 1];
        }
        let mut fill = centre_starts.clone();
        let n = circles.len();
        let mut by_centre = ByCentre {
            starts: centre_starts,
            x_m: vec![0.0; n],
            y_m: vec![0.0; n],
            radius_m: vec![0.0; n],
            height_m: vec![0.0; n],
        };
        for c in &circles {
            let slot = &mut fill[centre_cell(c)];
            let k = *slot as usize;
            by_centre.x_m[k] = c.x_m;
            by_centre.y_m[k] = c.y_m;
            by_centre.radius_m[k] = c.radius_m;
            by_centre.height_m[k] = c.height_m;
            *slot += 1;
        }
        let max_radius_m = circles.iter().map(|c| c.radius_m).fold(0.0, f64::max);
        Self {
            circles,
            min_x_m: lo_x,
            min_y_m: lo_y,
            cell_m,
            inv_cell_per_m: inv,
            nx,
            ny,
            starts,
            items,
            by_centre,
            max_radius_m,
        }
    }

    /// The largest radius, m (0 without circles).
    pub fn max_radius_m(&self) -> f64 {
        self.max_radius_m
    }

    /// Every circle, once each.
    pub fn circles(&self) -> &[Circle] {
        &self.circles
    }

    #[inline(always)]
    fn cell(&self, ix: usize, iy: usize) -> &[Circle] {
        let i = iy * self.nx + ix;
        let (a, b) = (self.starts[i] as usize, self.starts[i + 1] as usize);
        &self.items[a..b]
    }

    /// Calls `visit` with each circle whose cell overlaps the axis-aligned box (a circle may
    /// come more than once).
    pub fn for_each_near(
        &self,
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
        mut visit: impl FnMut(&Circle),
    ) {
        if self.circles.is_empty() {
            return;
        }
        let clamp_x = |x: f64| ((x - self.min_x_m) * self.inv_cell_per_m).floor();
        let clamp_y = |y: f64| ((y - self.min_y_m) * self.inv_cell_per_m).floor();
        let (fx0, fx1, fy0, fy1) = (clamp_x(x0), clamp_x(x1), clamp_y(y0), clamp_y(y1));
        if fx1 < 0.0 || fy1 < 0.0 || fx0 >= self.nx as f64 || fy0 >= self.ny as f64 {
            return;
        }
        let ix0 = fx0.max(0.0) as usize;
        let iy0 = fy0.max(0.0) as usize;
        let ix1 = (fx1 as usize).min(self.nx - 1);
        let iy1 = (fy1 as usize).min(self.ny - 1);
        for iy in iy0..=iy1 {
            for ix in ix0..=ix1 {
                self.cell(ix, iy).iter().for_each(&mut visit);
            }
        }
    }

    /// Calls `visit` with runs of circles that together hold, once each, every circle whose
    /// centre lies within `radius_m` of `(x_m, y_m)`; circles a little beyond may come too
    /// (whole cells are handed out), so the caller still tests distance.
    pub fn for_each_run_in_disc(
        &self,
        x_m: f64,
        y_m: f64,
        radius_m: f64,
        mut visit: impl FnMut(CircleColumns<'_>),
    ) {
        if self.circles.is_empty() || radius_m.is_nan() || radius_m < 0.0 {
            return;
        }
        let inv = self.inv_cell_per_m;
        let fy0 = ((y_m - radius_m - self.min_y_m) * inv).floor();
        let fy1 = ((y_m + radius_m - self.min_y_m) * inv).floor();
        if fy1 < 0.0 || fy0 >= self.ny as f64 || fy0.is_nan() || fy1.is_nan() {
            return;
        }
        let iy0 = fy0.max(0.0) as usize;
        let iy1 = (fy1 as usize).min(self.ny - 1);
        let b = &self.by_centre;
        for iy in iy0..=iy1 {
            // The disc's x extent over this grid row is widest at the row's point nearest the
            // disc centre. A centre binned by rounding may sit a hair outside its row, hence
            // the slack; centres clamped into the first or last row may sit anywhere beyond
            // it, so those rows take the disc's full width.
            let row_lo = self.min_y_m + iy as f64 * self.cell_m;
            let mut gap = ((row_lo - y_m).max(y_m - (row_lo + self.cell_m)) - 1e-9).max(0.0);
            if iy == 0 || iy == self.ny - 1 {
                gap = 0.0;
            }
            let half_sq = radius_m * radius_m - gap * gap;
            if half_sq < 0.0 {
                continue;
            }
            let half = half_sq.sqrt();
            let fx0 = ((x_m - half - self.min_x_m) * inv).floor();
            let fx1 = ((x_m + half - self.min_x_m) * inv).floor();
            if fx1 < 0.0 || fx0 >= self.nx as f64 || fx0.is_nan() || fx1.is_nan() {
                continue;
            }
            let ix0 = fx0.max(0.0) as usize;
            let ix1 = (fx1 as usize).min(self.nx - 1);
            let a = b.starts[iy * self.nx + ix0] as usize;
            let e = b.starts[iy * self.nx + ix1 + 1] as usize;
            if a < e {
                visit(CircleColumns {
                    x_m: &b.x_m[a..e],
                    y_m: &b.y_m[a..e],
                    radius_m: &b.radius_m[a..e],
                    height_m: &b.height_m[a..e],
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded uniform draw in [0, 1) (an LCG: the test needs no distribution, only spread).
    fn lcg(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The runs of a disc query hold each circle at most once and every circle whose centre is
    /// in the disc, from inside and outside the grid, for discs small and large.
    #[test]
    fn disc_runs_hold_every_centre_in_the_disc_once() {
        let mut u = lcg(12345);
        let mut circles: Vec<Circle> = (0..400)
            .map(|_| Circle {
                x_m: u() * 6.0 - 3.0,
                y_m: u() * 3.0 - 1.0,
                radius_m: 0.001 + 0.1 * u(),
                height_m: u(),
            })
            .collect();
        circles.push(Circle {
            x_m: 10.0,
            y_m: 10.0,
            radius_m: 0.02,
            height_m: 1.0,
        });
        let index = CircleIndex::new(circles.clone(), 0.25);
        assert_eq!(
            index.max_radius_m(),
            circles.iter().map(|c| c.radius_m).fold(0.0, f64::max)
        );
        for k in 0..300 {
            let (x, y) = (u() * 16.0 - 5.0, u() * 16.0 - 5.0);
            let radius = if k % 3 == 0 { 0.3 * u() } else { 6.0 * u() };
            let mut seen = Vec::new();
            index.for_each_run_in_disc(x, y, radius, |run| {
                seen.extend(
                    (0..run.len())
                        .filter_map(|i| run.get(i))
                        .map(|c| (c.x_m, c.y_m)),
                );
            });
            let mut unique = seen.clone();
            unique.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
            unique.dedup();
            assert_eq!(unique.len(), seen.len(), "query {k}: a circle came twice");
            for c in &circles {
                if (c.x_m - x).hypot(c.y_m - y) <= radius {
                    assert!(seen.contains(&(c.x_m, c.y_m)), "query {k} missed {c:?}");
                }
            }
        }
        let mut none = 0;
        CircleIndex::new(Vec::new(), 0.25).for_each_run_in_disc(0.0, 0.0, 5.0, |_| none += 1);
        index.for_each_run_in_disc(0.0, 0.0, f64::NAN, |_| none += 1);
        assert_eq!(none, 0);
    }
}
