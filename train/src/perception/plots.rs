//! The point plots and labels of `Felipe-Tommaselli/nn_lidar_perception` (MIT) as
//! [`LabelledScan`]s.
//!
//! **The plots** (`data/recorded_data/train1/image<step>.png`, written by the repository's
//! labelling tool `src/utils/lidar_tag.py`): a 5 × 5 in figure at 120 dpi (600 × 600 px) whose
//! axes fill 5 %…95 % of it (pixels 30…570 both ways), x (lateral, + right) −1.0…1.2 m, y
//! (forward) −0.25…3.0 m, the LiDAR at (0, 0) facing up; each return a '.' marker of size 14
//! (a disc of 13 px: radius ≈ 6.6 px, 0.027 m across, 0.040 m along) in #40b255 on white.
//! Checked on the data: the markers are clipped at pixels 30 and 570, and every labelled point
//! falls on a marker (84 of 84 label points of 21 scans with y counted from the bottom; 3 of 84
//! from the top, 22 of 84 with x mirrored).
//!
//! **The points.** A 1,081-beam scan's markers overlap into strokes, so single returns cannot
//! be recovered; the marker *centres* can: a pixel is a centre when the whole disc of
//! [`PlotGeometry::erosion_radius_px`] around it is ink (a morphological erosion by a disc a
//! little smaller than the marker, tolerant of the anti-aliased rim). The centres are then
//! pooled on a [`PlotGeometry::lattice_m`] lattice, one point per occupied lattice cell at the
//! mean of its centres. Points are therefore the plotted returns' locations to about a pixel
//! (4 mm lateral, 6 mm forward), at a density that is not the LiDAR's.
//!
//! **The labels** (`data/recorded_data/tags/Label_Data1.csv`: `step, L_x0, L_y0, L_x1, L_y1,
//! L_x2, L_y2, L_x3, L_y3`): four clicked display pixels per scan less the 30 px margin, y from
//! the bottom; points 0–1 one row line, 2–3 the other. The side of each line is taken from
//! its lateral position at the robot (the click order is not trusted).
//!
//! **Frames.** Plot (x right, y forward) → base_link (x forward, y left): `x_b = y_p`,
//! `y_b = −x_p`, the LiDAR at base_link's origin.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::scan::{split_of, LabelledScan, RowGeometry, RowLine, Split};
use super::PerceptionError;

/// Where a plot's axes lie and what they show (defaults: `lidar_tag.py`'s figure).
#[derive(Debug, Clone, PartialEq)]
pub struct PlotGeometry {
    /// Image side, px. Default 600.
    pub image_px: u32,
    /// First and one-past-last pixel of the axes, both ways. Default [30, 570].
    pub axes_px: [u32; 2],
    /// Lateral range (plot x, + right), m. Default [−1.0, 1.2].
    pub x_range_m: [f64; 2],
    /// Forward range (plot y, + up), m. Default [−0.25, 3.0].
    pub y_range_m: [f64; 2],
    /// Share of the marker colour's contrast with white at which a pixel is ink. Default 0.5.
    pub ink_threshold: f64,
    /// The marker colour's darkest channel, 0–255 (#40b255: 0x40). Default 64.
    pub marker_min_channel: u8,
    /// Radius of the erosion disc, px: a little under the markers' 6.6 px. Default 5.0.
    pub erosion_radius_px: f64,
    /// Side of the lattice the marker centres are pooled on, m. Default 0.02.
    pub lattice_m: f64,
}

impl Default for PlotGeometry {
    fn default() -> Self {
        Self {
            image_px: 600,
            axes_px: [30, 570],
            x_range_m: [-1.0, 1.2],
            y_range_m: [-0.25, 3.0],
            ink_threshold: 0.5,
            marker_min_channel: 64,
            erosion_radius_px: 5.0,
            lattice_m: 0.02,
        }
    }
}

impl PlotGeometry {
    fn axes_len_px(&self) -> f64 {
        f64::from(self.axes_px[1] - self.axes_px[0])
    }

    /// A point of the plot in display pixels from the axes' lower-left corner (the labels'
    /// units) → base_link (x forward, y left), m.
    pub fn axes_px_to_base(&self, u_px: f64, v_px: f64) -> [f32; 2] {
        let n = self.axes_len_px();
        let xp = self.x_range_m[0] + u_px * (self.x_range_m[1] - self.x_range_m[0]) / n;
        let yp = self.y_range_m[0] + v_px * (self.y_range_m[1] - self.y_range_m[0]) / n;
        [yp as f32, (-xp) as f32]
    }

    /// The centre of image pixel (column, row from the top) → base_link, m.
    pub fn pixel_to_base(&self, col: u32, row: u32) -> [f32; 2] {
        let u = f64::from(col) + 0.5 - f64::from(self.axes_px[0]);
        let v = f64::from(self.image_px) - (f64::from(row) + 0.5) - f64::from(self.axes_px[0]);
        self.axes_px_to_base(u, v)
    }
}

/// An RGBA image's ink mask: per pixel (row-major from the top), whether it is marker ink
/// (its darkest channel, composited over white, at least `ink_threshold` of the way from
/// white to the marker's darkest channel).
fn ink_mask(rgba: &[u8], g: &PlotGeometry) -> Vec<bool> {
    let contrast = 255.0 - f64::from(g.marker_min_channel);
    rgba.chunks_exact(4)
        .map(|p| {
            let a = f64::from(p[3]) / 255.0;
            let darkest = f64::from(p[0].min(p[1]).min(p[2]));
            let over_white = a * darkest + (1.0 - a) * 255.0;
            (255.0 - over_white) >= g.ink_threshold * contrast
        })
        .collect()
}

/// Decodes a PNG into 8-bit RGBA, whatever its colour type.
fn decode_rgba(path: &Path) -> Result<(u32, u32, Vec<u8>), PerceptionError> {
    let png_err = |source| PerceptionError::Png {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(|e| PerceptionError::io(path, e))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    let (w, h) = (info.width, info.height);
    let px = w as usize * h as usize;
    let mut rgba = Vec::with_capacity(px * 4);
    for row in buf.chunks_exact(info.line_size).take(h as usize) {
        match info.color_type {
            png::ColorType::Rgba => rgba.extend_from_slice(&row[..w as usize * 4]),
            png::ColorType::Rgb => {
                for p in row[..w as usize * 3].chunks_exact(3) {
                    rgba.extend_from_slice(&[p[0], p[1], p[2], 255]);
                }
            }
            png::ColorType::GrayscaleAlpha => {
                for p in row[..w as usize * 2].chunks_exact(2) {
                    rgba.extend_from_slice(&[p[0], p[0], p[0], p[1]]);
                }
            }
            // Grayscale; indexed images come out of EXPAND as RGB(A).
            _ => {
                for &p in &row[..w as usize] {
                    rgba.extend_from_slice(&[p, p, p, 255]);
                }
            }
        }
    }
    Ok((w, h, rgba))
}

/// The returns of one plot in base_link, m (module docs: erosion, then the lattice).
pub fn plot_points(path: &Path, g: &PlotGeometry) -> Result<Vec<[f32; 2]>, PerceptionError> {
    let (w, h, rgba) = decode_rgba(path)?;
    if w != g.image_px || h != g.image_px {
        return Err(PerceptionError::PlotSize {
            path: path.display().to_string(),
            found_w: w,
            found_h: h,
            want: g.image_px,
        });
    }
    Ok(points_of_image(&ink_mask(&rgba, g), w, g))
}

fn points_of_image(ink: &[bool], w: u32, g: &PlotGeometry) -> Vec<[f32; 2]> {
    let r = g.erosion_radius_px;
    let ri = r.floor() as i64;
    let disc: Vec<(i64, i64)> = (-ri..=ri)
        .flat_map(|dy| (-ri..=ri).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| ((dx * dx + dy * dy) as f64) <= r * r)
        .collect();
    let [lo, hi] = [i64::from(g.axes_px[0]), i64::from(g.axes_px[1])];
    let inside = |c: i64, r: i64| c >= lo && c < hi && r >= lo && r < hi;
    let at = |c: i64, r: i64| inside(c, r) && ink[(r * i64::from(w) + c) as usize];
    // Lattice cell (i, j) → (sum x, sum y, count), in a BTreeMap for a fixed output order.
    let mut cells: BTreeMap<(i64, i64), (f64, f64, u32)> = BTreeMap::new();
    for row in lo..hi {
        for col in lo..hi {
            if !at(col, row) || !disc.iter().all(|&(dx, dy)| at(col + dx, row + dy)) {
                continue;
            }
            let p = g.pixel_to_base(col as u32, row as u32);
            let key = (
                (f64::from(p[0]) / g.lattice_m).floor() as i64,
                (f64::from(p[1]) / g.lattice_m).floor() as i64,
            );
            let e = cells.entry(key).or_insert((0.0, 0.0, 0));
            e.0 += f64::from(p[0]);
            e.1 += f64::from(p[1]);
            e.2 += 1;
        }
    }
    cells
        .values()
        .map(|&(sx, sy, n)| [(sx / f64::from(n)) as f32, (sy / f64::from(n)) as f32])
        .collect()
}

/// One label: the scan's step and its two lines in the plot's axes pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotLabel {
    /// The scan's number (`image<step>.png`).
    pub step: u64,
    /// The four clicked points, axes pixels (x from the left, y from the bottom).
    pub points_px: [[f64; 2]; 4],
}

/// Reads a labels CSV (header and blank lines skipped); a line that is neither is an error
/// naming it.
pub fn read_labels(path: &Path) -> Result<Vec<PlotLabel>, PerceptionError> {
    let text = std::fs::read_to_string(path).map_err(|e| PerceptionError::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if line.trim().is_empty() || fields.first() == Some(&"step") {
            continue;
        }
        let bad = |reason: String| PerceptionError::Label {
            path: path.display().to_string(),
            line: i + 1,
            reason,
        };
        if fields.len() != 9 {
            return Err(bad(format!("{} fields, a label has 9", fields.len())));
        }
        let step: u64 = fields[0]
            .parse()
            .map_err(|_| bad(format!("step `{}` is not a number", fields[0])))?;
        let mut points_px = [[0.0; 2]; 4];
        for (k, f) in fields[1..].iter().enumerate() {
            let v: f64 = f
                .parse()
                .map_err(|_| bad(format!("coordinate `{f}` is not a number")))?;
            points_px[k / 2][k % 2] = v;
        }
        out.push(PlotLabel { step, points_px });
    }
    Ok(out)
}

/// The two lines of a label in base_link, left first (by their lateral position at the
/// robot), or `None` when they do not make a corridor.
pub fn label_rows(label: &PlotLabel, g: &PlotGeometry) -> Option<(RowLine, RowLine)> {
    let p = |k: usize| g.axes_px_to_base(label.points_px[k][0], label.points_px[k][1]);
    let first = RowLine {
        a_m: p(0),
        b_m: p(1),
    };
    let second = RowLine {
        a_m: p(2),
        b_m: p(3),
    };
    if RowGeometry::from_lines(&first, &second).is_some() {
        Some((first, second))
    } else if RowGeometry::from_lines(&second, &first).is_some() {
        Some((second, first))
    } else {
        None
    }
}

/// How a recording's plots were converted.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ConversionReport {
    /// Scans converted.
    pub scans: usize,
    /// Of them, in the validation split.
    pub validation: usize,
    /// Labels whose two lines make no corridor (skipped).
    pub bad_labels: Vec<u64>,
    /// Labels without a plot (skipped).
    pub missing_plots: Vec<u64>,
    /// Plots without a label (skipped).
    pub unlabelled_plots: usize,
}

/// How scans are split (see [`split_of`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitSettings {
    /// Consecutive scan numbers per block. Default 200.
    pub block_len: u64,
    /// Share of blocks held out. Default 0.2.
    pub validation_share: f64,
    /// Seed of the block hash. Default 26.
    pub seed: u64,
}

impl Default for SplitSettings {
    fn default() -> Self {
        Self {
            block_len: 200,
            validation_share: 0.2,
            seed: 26,
        }
    }
}

/// Converts every labelled plot of `plots_dir` (`image<step>.png`) with `labels`, in step
/// order; `name` prefixes the scan ids (`<name>/image<step>`).
pub fn convert(
    plots_dir: &Path,
    labels: &[PlotLabel],
    name: &str,
    g: &PlotGeometry,
    split: &SplitSettings,
) -> Result<(Vec<LabelledScan>, ConversionReport), PerceptionError> {
    let mut report = ConversionReport::default();
    let entries = std::fs::read_dir(plots_dir).map_err(|e| PerceptionError::io(plots_dir, e))?;
    let mut plots: BTreeMap<u64, PathBuf> = BTreeMap::new();
    for e in entries {
        let path = e.map_err(|e| PerceptionError::io(plots_dir, e))?.path();
        let step = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("image"))
            .and_then(|n| n.strip_suffix(".png"))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(step) = step {
            plots.insert(step, path);
        }
    }
    let mut by_step: BTreeMap<u64, PlotLabel> = BTreeMap::new();
    for l in labels {
        by_step.insert(l.step, *l);
    }
    report.unlabelled_plots = plots.keys().filter(|s| !by_step.contains_key(s)).count();
    let mut scans = Vec::new();
    for (step, label) in &by_step {
        let Some(path) = plots.get(step) else {
            report.missing_plots.push(*step);
            continue;
        };
        let Some((left_row, right_row)) = label_rows(label, g) else {
            report.bad_labels.push(*step);
            continue;
        };
        let s = split_of(*step, split.block_len, split.validation_share, split.seed);
        report.validation += usize::from(s == Split::Validation);
        scans.push(LabelledScan {
            id: format!("{name}/image{step}"),
            split: s,
            points_xy_m: plot_points(path, g)?,
            points_xyz_m: Vec::new(),
            left_row,
            right_row,
        });
    }
    report.scans = scans.len();
    Ok((scans, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic plot: white, with markers (discs of radius 6.6 px in #40b255) at the given
    /// base_link points, as the labelling tool draws them.
    fn draw(points: &[[f64; 2]], g: &PlotGeometry) -> Vec<bool> {
        let n = g.image_px as usize;
        let mut rgba = vec![255u8; n * n * 4];
        let (sx, sy) = (
            g.axes_len_px() / (g.x_range_m[1] - g.x_range_m[0]),
            g.axes_len_px() / (g.y_range_m[1] - g.y_range_m[0]),
        );
        for &[xb, yb] in points {
            // base_link → plot → display px → image (col, row from the top).
            let u = f64::from(g.axes_px[0]) + (-yb - g.x_range_m[0]) * sx;
            let v = f64::from(g.axes_px[0]) + (xb - g.y_range_m[0]) * sy;
            let (cx, cy) = (u, f64::from(g.image_px) - v);
            for row in 0..n {
                for col in 0..n {
                    let (dx, dy) = (col as f64 + 0.5 - cx, row as f64 + 0.5 - cy);
                    if dx.hypot(dy) <= 6.6 {
                        rgba[(row * n + col) * 4..(row * n + col) * 4 + 3]
                            .copy_from_slice(&[0x40, 0xb2, 0x55]);
                    }
                }
            }
        }
        ink_mask(&rgba, g)
    }

    #[test]
    fn marker_centres_come_back_within_a_pixel() {
        let g = PlotGeometry::default();
        // Isolated markers and a dense stroke (a row of returns 5 mm apart).
        let mut truth = vec![[0.5, 0.3], [1.2, -0.6], [2.5, 0.0], [0.1, 0.9]];
        truth.extend((0..120).map(|k| [0.3 + 0.005 * f64::from(k), -0.35]));
        let pts = points_of_image(&draw(&truth, &g), g.image_px, &g);
        assert!(!pts.is_empty());
        // Every recovered point is within a pixel and a half of a true return (a pixel is
        // 6.0 mm forward, 4.1 mm lateral), and every isolated marker is found.
        let near = |p: &[f32; 2], t: &[f64; 2]| {
            ((f64::from(p[0]) - t[0]) / 0.00602).hypot((f64::from(p[1]) - t[1]) / 0.00407) <= 1.5
        };
        for p in &pts {
            let ok = truth.iter().any(|t| near(p, t))
                || (f64::from(p[1]) + 0.35).abs() < 0.007
                    && (0.29..0.91).contains(&f64::from(p[0]));
            assert!(ok, "{p:?} is no return");
        }
        for t in &truth[..4] {
            assert!(pts.iter().any(|p| near(p, t)), "{t:?} not found");
        }
        // The stroke comes back as a line of lattice points along its length.
        let stroke = pts
            .iter()
            .filter(|p| (f64::from(p[1]) + 0.35).abs() < 0.01)
            .count();
        assert!(stroke >= 25, "{stroke} stroke points");
    }

    #[test]
    fn labels_read_and_map_to_the_axes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("l.csv");
        std::fs::write(
            &p,
            "step, L_x0, L_y0, L_x1, L_y1, L_x2, L_y2, L_x3, L_y3\n\n\
             7, 321, 102, 312, 246, 166, 95,  157, 219\n",
        )
        .expect("write");
        let l = read_labels(&p).expect("labels");
        assert_eq!(l.len(), 1);
        let g = PlotGeometry::default();
        // Axes pixel (0, 0) is the plot's (−1.0, −0.25); (540, 540) its (1.2, 3.0).
        assert_eq!(g.axes_px_to_base(0.0, 0.0), [-0.25, 1.0]);
        let far = g.axes_px_to_base(540.0, 540.0);
        assert!((far[0] - 3.0).abs() < 1e-6 && (far[1] + 1.2).abs() < 1e-6);
        // The lines were clicked right first here: the sides come from their positions.
        let (left, right) = label_rows(&l[0], &g).expect("a corridor");
        assert!(
            left.a_m[1] > 0.0 && right.a_m[1] < 0.0,
            "{left:?} {right:?}"
        );
        std::fs::write(&p, "7, 1, 2, 3\n").expect("write");
        let e = read_labels(&p).expect_err("short line").to_string();
        assert!(e.contains(":1: 4 fields"), "{e}");
    }
}
