//! Label-free steering and row geometry from the robot's grid: the baselines a learned model
//! must beat. Both read the same observation the model reads (occupied cells, any band, at
//! their centres).
//!
//! - **Centroid** ([`centroid_steer`]): the occupied cells ahead of the robot (0 < x) within
//!   [`CENTROID_HALF_WIDTH_M`] of it sideways, split by side (y > 0 left, y < 0 right); steer
//!   toward the midpoint of the two sides' centroids, `atan2(y_mid, x_mid)`. `None` when a side
//!   is empty. The lateral window keeps the corridor's own rows (±s/2) and drops the
//!   neighbouring ones (±3s/2): without it a field of view wider on one side (the real plots
//!   show 1.2 m right, 1.0 m left) pulls the centroid toward that side.
//! - **Line fit** ([`fit_rows`]): two parallel lines, a Hough vote then least squares. For each
//!   row angle θ in ±`max_heading_rad` (step `heading_step_rad`), the cells' lateral coordinate
//!   `u = −x sin θ + y cos θ` is histogrammed; a pair (u_L > 0 > u_R, spacing in
//!   `spacing_m`) scores the cells within `band_m` of either line; the best (θ, u_L, u_R) is
//!   refined by least squares on its inliers (the pooled within-row scatter's principal axis
//!   is the direction, each row's mean its lateral position), twice. Heading −θ, offset
//!   −(u_L + u_R)/2 as in [`RowGeometry`].
use super::scan::RowGeometry;
use phantom_core::grid::GridSettings;

/// Occupied cells (any band) as their centres, m, base_link.
pub fn occupied_cells(obs: &[f32], grid: &GridSettings) -> Vec<[f64; 2]> {
    let (nx, ny) = (grid.cells_x as usize, grid.cells_y as usize);
    let n = nx * ny;
    let r = grid.resolution_m;
    (0..n)
        .filter(|&c| obs.chunks_exact(n).any(|band| band[c] > 0.0))
        .map(|c| {
            let (ix, iy) = (c % nx, c / nx);
            [
                grid.origin_x_m + (ix as f64 + 0.5) * r,
                grid.origin_y_m + (iy as f64 + 0.5) * r,
            ]
        })
        .collect()
}

/// Half-width of the centroid heuristic's window, m: one typical row spacing.
pub const CENTROID_HALF_WIDTH_M: f64 = 0.75;

/// The centroid heuristic's steer, rad (positive: left); `None` when a side has no cell ahead.
pub fn centroid_steer(cells: &[[f64; 2]]) -> Option<f64> {
    let (mut l, mut r) = ([0.0f64; 3], [0.0f64; 3]);
    for &[x, y] in cells
        .iter()
        .filter(|p| p[0] > 0.0 && p[1].abs() < CENTROID_HALF_WIDTH_M)
    {
        let side = if y > 0.0 { &mut l } else { &mut r };
        side[0] += x;
        side[1] += y;
        side[2] += 1.0;
    }
    if l[2] == 0.0 || r[2] == 0.0 {
        return None;
    }
    let xm = 0.5 * (l[0] / l[2] + r[0] / r[2]);
    let ym = 0.5 * (l[1] / l[2] + r[1] / r[2]);
    Some(ym.atan2(xm))
}

/// The line fit's search ranges.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFitSettings {
    /// Largest |row angle| searched, rad. Default 0.7.
    pub max_heading_rad: f64,
    /// Angle step of the vote, rad. Default 0.01.
    pub heading_step_rad: f64,
    /// Lateral bin of the vote, m. Default 0.02.
    pub lateral_step_m: f64,
    /// Half-width of a row's band of cells, m. Default 0.09 (a cell's half diagonal).
    pub band_m: f64,
    /// Row spacings searched, m. Default [0.45, 1.0].
    pub spacing_m: [f64; 2],
}

impl Default for LineFitSettings {
    fn default() -> Self {
        Self {
            max_heading_rad: 0.7,
            heading_step_rad: 0.01,
            lateral_step_m: 0.02,
            band_m: 0.09,
            spacing_m: [0.45, 1.0],
        }
    }
}

/// Two parallel rows fitted to `cells` (module docs); `None` without a pair of rows.
pub fn fit_rows(cells: &[[f64; 2]], s: &LineFitSettings) -> Option<RowGeometry> {
    if cells.len() < 4 {
        return None;
    }
    let steps = (s.max_heading_rad / s.heading_step_rad).round() as i64;
    let du = s.lateral_step_m;
    let half = 1.5f64.max(s.spacing_m[1] + 0.5);
    let bins = (2.0 * half / du).ceil() as usize + 1;
    let w = (s.band_m / du).round() as i64;
    let (smin, smax) = (
        (s.spacing_m[0] / du).round() as usize,
        (s.spacing_m[1] / du).round() as usize,
    );
    let mut best: Option<(f64, f64, f64, f64)> = None; // (score, θ, u_L, u_R)
    let mut hist = vec![0.0f64; bins];
    let mut window = vec![0.0f64; bins];
    for k in -steps..=steps {
        let theta = k as f64 * s.heading_step_rad;
        let (sn, cs) = theta.sin_cos();
        hist.iter_mut().for_each(|h| *h = 0.0);
        for &[x, y] in cells {
            let u = -x * sn + y * cs;
            let b = ((u + half) / du).round();
            if b >= 0.0 && (b as usize) < bins {
                hist[b as usize] += 1.0;
            }
        }
        // Cells within ±band of each bin.
        for (i, out) in window.iter_mut().enumerate() {
            let lo = (i as i64 - w).max(0) as usize;
            let hi = ((i as i64 + w) as usize).min(bins - 1);
            *out = hist[lo..=hi].iter().sum();
        }
        let zero = (half / du).round() as usize;
        for il in zero + 1..bins {
            for sp in smin..=smax {
                let Some(ir) = il.checked_sub(sp) else { break };
                if ir >= zero {
                    continue;
                }
                let score = window[il] + window[ir];
                // Ties: the first found (smallest |θ| order is not needed; the scan order is fixed).
                if best.is_none_or(|b| score > b.0) {
                    let u = |i: usize| i as f64 * du - half;
                    best = Some((score, theta, u(il), u(ir)));
                }
            }
        }
    }
    let (_, mut theta, mut ul, mut ur) = best?;
    // Least squares on the inliers, twice.
    for _ in 0..2 {
        let (sn, cs) = theta.sin_cos();
        let mut sides: [Vec<[f64; 2]>; 2] = [Vec::new(), Vec::new()];
        for &p in cells {
            let u = -p[0] * sn + p[1] * cs;
            if (u - ul).abs() <= 2.0 * s.band_m {
                sides[0].push(p);
            } else if (u - ur).abs() <= 2.0 * s.band_m {
                sides[1].push(p);
            }
        }
        if sides.iter().any(|v| v.len() < 2) {
            break;
        }
        let mut sxx = 0.0;
        let mut sxy = 0.0;
        let mut syy = 0.0;
        let mut means = [[0.0f64; 2]; 2];
        for (side, m) in sides.iter().zip(means.iter_mut()) {
            let n = side.len() as f64;
            *m = [
                side.iter().map(|p| p[0]).sum::<f64>() / n,
                side.iter().map(|p| p[1]).sum::<f64>() / n,
            ];
            for p in side {
                let (dx, dy) = (p[0] - m[0], p[1] - m[1]);
                sxx += dx * dx;
                sxy += dx * dy;
                syy += dy * dy;
            }
        }
        // Principal axis of [[sxx, sxy], [sxy, syy]].
        let t = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        if t.abs() > s.max_heading_rad + 0.1 {
            break;
        }
        theta = t;
        let (sn, cs) = theta.sin_cos();
        ul = -means[0][0] * sn + means[0][1] * cs;
        ur = -means[1][0] * sn + means[1][1] * cs;
    }
    (ul > ur).then_some(RowGeometry {
        heading_rad: -theta,
        offset_m: -0.5 * (ul + ur),
        spacing_m: ul - ur,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cell centres of two rows (spacing `s`, rows at angle θ, the robot `offset` left of the
    /// centre line), on the 0.125 m grid of ±1.5 m, cells ahead only.
    fn rows(theta: f64, offset: f64, s: f64) -> Vec<[f64; 2]> {
        let (sn, cs) = theta.sin_cos();
        let mut cells = Vec::new();
        for ix in 0..24 {
            for iy in 0..24 {
                let (x, y) = (
                    -1.5 + (ix as f64 + 0.5) * 0.125,
                    -1.5 + (iy as f64 + 0.5) * 0.125,
                );
                let u = -x * sn + y * cs + offset;
                if x > -0.2 && ((u - s / 2.0).abs() < 0.0625 || (u + s / 2.0).abs() < 0.0625) {
                    cells.push([x, y]);
                }
            }
        }
        cells
    }

    #[test]
    fn the_line_fit_finds_rows_of_cells() {
        for (theta, offset, s) in [(0.0, 0.0, 0.76), (0.3, 0.1, 0.65), (-0.45, -0.12, 0.8)] {
            let g = fit_rows(&rows(theta, offset, s), &LineFitSettings::default()).expect("rows");
            assert!((g.heading_rad + theta).abs() < 0.06, "{theta}: {g:?}");
            assert!((g.offset_m - offset).abs() < 0.05, "{offset}: {g:?}");
            // Rows rasterised on 0.125 m cells: the spacing comes back to within a cell.
            assert!((g.spacing_m - s).abs() < 0.13, "{s}: {g:?}");
        }
        assert_eq!(fit_rows(&[[0.5, 0.5]], &LineFitSettings::default()), None);
    }

    #[test]
    fn the_centroid_steers_toward_the_corridor() {
        // Robot left of centre: the rows' midpoint is to its right.
        let s = centroid_steer(&rows(0.0, 0.15, 0.76)).expect("both sides");
        assert!(s < -0.05, "{s}");
        // Rows turning left (robot turned right of them): steer left.
        let s = centroid_steer(&rows(0.3, 0.0, 0.76)).expect("both sides");
        assert!(s > 0.05, "{s}");
        assert_eq!(centroid_steer(&[[1.0, 0.4]]), None);
    }
}
