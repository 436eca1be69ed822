//! A uniform grid over the circles, so a ray or a footprint tests only the circles near it.
//!
//! Compressed rows: `starts[cell]..starts[cell + 1]` indexes `items`, the circles whose
//! bounding box overlaps that cell (a circle may be listed in several cells). A ray walks the
//! cells it crosses in order (Amanatides–Woo) and stops once the nearest hit found so far lies
//! before the far edge of the current cell: nothing in a later cell can be nearer.
use super::circle::Circle;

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
        }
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

    /// Walks the ray `(ox, oy) + t·(dx, dy)` (unit direction) over `t ∈ [0, t_max]`, calling
    /// `hit(circle, t_entry)` for each circle it enters, cell by cell in order of distance.
    /// `hit` returns the distance beyond which it no longer cares (its nearest hit so far);
    /// the walk stops when the next cell starts beyond that.
    #[inline]
    pub fn cast(
        &self,
        ox: f64,
        oy: f64,
        dx: f64,
        dy: f64,
        t_max: f64,
        mut hit: impl FnMut(&Circle, f64) -> f64,
    ) {
        if self.circles.is_empty() {
            return;
        }
        // Clip the ray to the grid's box (slab test), so the walk starts inside it.
        let (bx0, by0) = (self.min_x_m, self.min_y_m);
        let (bx1, by1) = (
            bx0 + self.nx as f64 * self.cell_m,
            by0 + self.ny as f64 * self.cell_m,
        );
        let (mut t0, mut t1) = (0.0f64, t_max);
        for (o, d, lo, hi) in [(ox, dx, bx0, bx1), (oy, dy, by0, by1)] {
            if d == 0.0 {
                if o < lo || o >= hi {
                    return;
                }
            } else {
                let inv = 1.0 / d;
                let (a, b) = ((lo - o) * inv, (hi - o) * inv);
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 {
            return;
        }
        let (px, py) = (ox + t0 * dx, oy + t0 * dy);
        let mut ix =
            (((px - bx0) * self.inv_cell_per_m).floor().max(0.0) as usize).min(self.nx - 1);
        let mut iy =
            (((py - by0) * self.inv_cell_per_m).floor().max(0.0) as usize).min(self.ny - 1);
        let step_x: isize = if dx > 0.0 { 1 } else { -1 };
        let step_y: isize = if dy > 0.0 { 1 } else { -1 };
        let next_boundary = |i: usize, step: isize, lo: f64| {
            lo + (i as f64 + if step > 0 { 1.0 } else { 0.0 }) * self.cell_m
        };
        let mut t_next_x = if dx != 0.0 {
            (next_boundary(ix, step_x, bx0) - ox) / dx
        } else {
            f64::INFINITY
        };
        let mut t_next_y = if dy != 0.0 {
            (next_boundary(iy, step_y, by0) - oy) / dy
        } else {
            f64::INFINITY
        };
        let dt_x = if dx != 0.0 {
            self.cell_m / dx.abs()
        } else {
            f64::INFINITY
        };
        let dt_y = if dy != 0.0 {
            self.cell_m / dy.abs()
        } else {
            f64::INFINITY
        };
        let mut care = t1;
        loop {
            for c in self.cell(ix, iy) {
                if let Some(t) = c.ray_entry(ox, oy, dx, dy) {
                    if t <= care {
                        care = care.min(hit(c, t));
                    }
                }
            }
            let t_exit = t_next_x.min(t_next_y);
            if t_exit >= care || t_exit >= t1 {
                return;
            }
            if t_next_x < t_next_y {
                let n = ix as isize + step_x;
                if n < 0 || n >= self.nx as isize {
                    return;
                }
                ix = n as usize;
                t_next_x += dt_x;
            } else {
                let n = iy as isize + step_y;
                if n < 0 || n >= self.ny as isize {
                    return;
                }
                iy = n as usize;
                t_next_y += dt_y;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stem(x: f64, y: f64) -> Circle {
        Circle {
            x_m: x,
            y_m: y,
            radius_m: 0.02,
            height_m: 1.0,
        }
    }

    /// The walk finds exactly the nearest entry a brute-force scan finds, from inside and
    /// outside the grid, in every direction.
    #[test]
    fn cast_matches_brute_force() {
        let mut circles = Vec::new();
        let mut s = 12345u64;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            circles.push(Circle {
                x_m: u() * 6.0 - 3.0,
                y_m: u() * 6.0 - 3.0,
                radius_m: 0.01 + 0.1 * u(),
                height_m: 1.0,
            });
        }
        circles.push(stem(10.0, 10.0));
        let index = CircleIndex::new(circles.clone(), 0.25);
        for k in 0..400 {
            let (ox, oy) = (u() * 10.0 - 5.0, u() * 10.0 - 5.0);
            let a = u() * std::f64::consts::TAU;
            let (dx, dy) = (a.cos(), a.sin());
            let t_max = if k % 2 == 0 { 4.0 } else { 30.0 };
            let brute = circles
                .iter()
                .filter_map(|c| c.ray_entry(ox, oy, dx, dy))
                .filter(|t| *t <= t_max)
                .fold(f64::INFINITY, f64::min);
            let mut best = f64::INFINITY;
            index.cast(ox, oy, dx, dy, t_max, |_, t| {
                best = best.min(t);
                best
            });
            assert_eq!(best, brute, "ray {k} from ({ox}, {oy}) at {a}");
        }
    }
}
