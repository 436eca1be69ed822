//! One labelled scan (points and the corridor's two row lines, robot frame), the row geometry
//! its lines imply, its mirror image, the train/validation split, and the JSON Lines file.
//!
//! **Row geometry** from the two lines (each oriented forward, `d_L`, `d_R` unit): the rows'
//! direction `d = (d_L + d_R)/|d_L + d_R|` at angle θ in the robot frame, its left normal
//! `n = (−d_y, d_x)`; at the robot's station (the points of each line with `d·p = 0`) the
//! lines lie at lateral `u_L = n·p_L`, `u_R = n·p_R`. Then
//! - heading ψ = −θ: the robot's yaw relative to the rows (positive: turned left of them);
//! - offset = −(u_L + u_R)/2: the robot's lateral position from the corridor's centre line
//!   (positive: left of it);
//! - spacing = u_L − u_R;
//! - the correction −ψ − atan(offset / 1 m): the turn that heads for the centre line 1 m ahead
//!   (positive: turn left), whose sign a steering command should share.
use std::io::{BufRead, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::PerceptionError;

/// A crop row as a line through two of its points, robot frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowLine {
    /// One point of the row, (x, y) m.
    pub a_m: [f32; 2],
    /// Another, (x, y) m.
    pub b_m: [f32; 2],
}

impl RowLine {
    fn mirrored(self) -> Self {
        Self {
            a_m: [self.a_m[0], -self.a_m[1]],
            b_m: [self.b_m[0], -self.b_m[1]],
        }
    }

    /// The unit direction, oriented forward (+x), in f64; `None` for coincident points.
    fn direction(&self) -> Option<[f64; 2]> {
        let dx = f64::from(self.b_m[0]) - f64::from(self.a_m[0]);
        let dy = f64::from(self.b_m[1]) - f64::from(self.a_m[1]);
        let n = dx.hypot(dy);
        if n.is_nan() || n <= 1e-6 {
            return None;
        }
        let s = if dx < 0.0 { -1.0 } else { 1.0 };
        Some([s * dx / n, s * dy / n])
    }
}

/// Which part of a data set a scan belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used to fit.
    Train,
    /// Held out from fitting, to report on.
    Validation,
}

/// A LiDAR scan with its corridor's two crop rows labelled (the module docs of
/// [`crate::perception`] describe the file format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelledScan {
    /// Name, unique within its file (e.g. `train1/image17`).
    pub id: String,
    /// Train or validation.
    pub split: Split,
    /// A planar scan's returns, (x, y) m in base_link: replicated at every height band.
    #[serde(default)]
    pub points_xy_m: Vec<[f32; 2]>,
    /// A 3D scan's returns, (x, y, z) m in base_link.
    #[serde(default)]
    pub points_xyz_m: Vec<[f32; 3]>,
    /// The crop row on the robot's left.
    pub left_row: RowLine,
    /// The crop row on its right.
    pub right_row: RowLine,
}

/// Heading, offset and spacing of the corridor relative to the robot (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RowGeometry {
    /// The robot's yaw relative to the rows, rad (positive: turned left of them).
    pub heading_rad: f64,
    /// The robot's lateral position from the corridor's centre line, m (positive: left).
    pub offset_m: f64,
    /// Distance between the two rows, m.
    pub spacing_m: f64,
}

impl RowGeometry {
    /// The turn toward the centre line 1 m ahead, rad: −heading − atan(offset / 1 m).
    pub fn correction_rad(&self) -> f64 {
        -self.heading_rad - self.offset_m.atan()
    }

    /// The row geometry of two lines, left first; `None` when a line is degenerate, the lines
    /// are perpendicular-ish (more than 60° apart) or the left one is not left of the right
    /// one at the robot.
    pub fn from_lines(left: &RowLine, right: &RowLine) -> Option<Self> {
        let (dl, dr) = (left.direction()?, right.direction()?);
        if dl[0] * dr[0] + dl[1] * dr[1] < 0.5 {
            return None;
        }
        let (sx, sy) = (dl[0] + dr[0], dl[1] + dr[1]);
        let n = sx.hypot(sy);
        let d = [sx / n, sy / n];
        let normal = [-d[1], d[0]];
        let lateral_at_robot = |l: &RowLine, dir: [f64; 2]| {
            let a = [f64::from(l.a_m[0]), f64::from(l.a_m[1])];
            // p = a + t·dir with d·p = 0.
            let t = -(d[0] * a[0] + d[1] * a[1]) / (d[0] * dir[0] + d[1] * dir[1]);
            let p = [a[0] + t * dir[0], a[1] + t * dir[1]];
            normal[0] * p[0] + normal[1] * p[1]
        };
        let (ul, ur) = (lateral_at_robot(left, dl), lateral_at_robot(right, dr));
        if ul.is_nan() || ur.is_nan() || ul <= ur {
            return None;
        }
        Some(Self {
            heading_rad: -d[1].atan2(d[0]),
            offset_m: -0.5 * (ul + ur),
            spacing_m: ul - ur,
        })
    }
}

impl LabelledScan {
    /// The geometry its row lines imply.
    pub fn geometry(&self) -> Result<RowGeometry, PerceptionError> {
        RowGeometry::from_lines(&self.left_row, &self.right_row).ok_or_else(|| {
            PerceptionError::Rows {
                id: self.id.clone(),
                reason: format!(
                    "left {:?} and right {:?} are not two rows of a corridor (a line of two \
                     equal points, lines more than 60° apart, or left not left of right)",
                    self.left_row, self.right_row
                ),
            }
        })
    }

    /// The scan seen in a mirror across the robot's x axis (y → −y; the rows change sides).
    pub fn mirrored(&self) -> Self {
        Self {
            id: format!("{}/mirrored", self.id),
            split: self.split,
            points_xy_m: self.points_xy_m.iter().map(|&[x, y]| [x, -y]).collect(),
            points_xyz_m: self
                .points_xyz_m
                .iter()
                .map(|&[x, y, z]| [x, -y, z])
                .collect(),
            left_row: self.right_row.mirrored(),
            right_row: self.left_row.mirrored(),
        }
    }
}

/// SplitMix64's output function: a fixed, well-mixed hash of `x`.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The split of the scan numbered `index` in its recording: scans come in blocks of
/// `block_len` consecutive numbers, and a block is validation when a fixed hash of
/// (`seed`, block) falls in the first `validation_share` of its range. Whole blocks, because
/// neighbouring scans of one drive are nearly the same scan: a per-scan split would validate
/// on the training data.
pub fn split_of(index: u64, block_len: u64, validation_share: f64, seed: u64) -> Split {
    let block = index / block_len.max(1);
    let h = mix(mix(seed) ^ block);
    // The top 53 bits as a uniform number in [0, 1).
    let u = (h >> 11) as f64 / (1u64 << 53) as f64;
    if u < validation_share {
        Split::Validation
    } else {
        Split::Train
    }
}

/// Writes scans as JSON Lines.
pub fn write_jsonl(path: &Path, scans: &[LabelledScan]) -> Result<(), PerceptionError> {
    let file = std::fs::File::create(path).map_err(|e| PerceptionError::io(path, e))?;
    let mut w = std::io::BufWriter::new(file);
    for s in scans {
        let line = serde_json::to_string(s).map_err(|e| PerceptionError::Scan {
            path: path.display().to_string(),
            line: 0,
            reason: e.to_string(),
        })?;
        writeln!(w, "{line}").map_err(|e| PerceptionError::io(path, e))?;
    }
    w.flush().map_err(|e| PerceptionError::io(path, e))
}

/// Reads a JSON Lines file of scans (blank lines skipped); every scan's rows must make a
/// corridor.
pub fn read_jsonl(path: &Path) -> Result<Vec<LabelledScan>, PerceptionError> {
    let file = std::fs::File::open(path).map_err(|e| PerceptionError::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| PerceptionError::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let scan: LabelledScan =
            serde_json::from_str(&line).map_err(|e| PerceptionError::Scan {
                path: path.display().to_string(),
                line: i + 1,
                reason: e.to_string(),
            })?;
        let finite = scan.points_xy_m.iter().flatten().all(|v| v.is_finite())
            && scan.points_xyz_m.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(PerceptionError::Scan {
                path: path.display().to_string(),
                line: i + 1,
                reason: "a point is not finite".into(),
            });
        }
        scan.geometry()?;
        out.push(scan);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(a: [f32; 2], b: [f32; 2]) -> RowLine {
        RowLine { a_m: a, b_m: b }
    }

    #[test]
    fn geometry_of_a_corridor_in_closed_form() {
        // Rows along x at y = +0.5 and −0.25: offset −0.125 (right of centre), spacing 0.75.
        let g = RowGeometry::from_lines(
            &line([0.0, 0.5], [1.0, 0.5]),
            &line([2.0, -0.25], [0.5, -0.25]),
        )
        .expect("a corridor");
        assert!(g.heading_rad.abs() < 1e-9, "{g:?}");
        assert!(
            (g.offset_m + 0.125).abs() < 1e-7 && (g.spacing_m - 0.75).abs() < 1e-7,
            "{g:?}"
        );
        // The robot turned left by 0.3 rad: in its frame the rows run at −0.3 rad; a centred
        // robot's rows pass at ±s/2 along the normal.
        let (s, c) = (-0.3f64).sin_cos();
        let row = |u: f64| {
            let p = |t: f64| [(t * c - u * s) as f32, (t * s + u * c) as f32];
            line(p(-1.0), p(2.0))
        };
        let g = RowGeometry::from_lines(&row(0.4), &row(-0.4)).expect("a corridor");
        assert!(
            (g.heading_rad - 0.3).abs() < 1e-6 && g.offset_m.abs() < 1e-6,
            "{g:?}"
        );
        assert!((g.spacing_m - 0.8).abs() < 1e-6);
        assert!((g.correction_rad() + 0.3).abs() < 1e-6);
        // Left must be left; lines must be roughly parallel.
        assert_eq!(RowGeometry::from_lines(&row(-0.4), &row(0.4)), None);
        assert_eq!(
            RowGeometry::from_lines(
                &line([0.0, 0.5], [1.0, 0.5]),
                &line([0.0, -0.5], [0.0, -1.5])
            ),
            None
        );
        assert_eq!(
            RowGeometry::from_lines(&line([0.0, 0.5], [0.0, 0.5]), &row(-0.4)),
            None
        );
    }

    #[test]
    fn the_mirror_negates_heading_and_offset() {
        let scan = LabelledScan {
            id: "a".into(),
            split: Split::Train,
            points_xy_m: vec![[1.0, 0.3]],
            points_xyz_m: vec![[1.0, -0.2, 0.5]],
            left_row: line([0.0, 0.45], [1.5, 0.6]),
            right_row: line([0.2, -0.3], [1.4, -0.1]),
        };
        let (g, m) = (
            scan.geometry().expect("corridor"),
            scan.mirrored().geometry().expect("corridor"),
        );
        assert!((g.heading_rad + m.heading_rad).abs() < 1e-9);
        assert!((g.offset_m + m.offset_m).abs() < 1e-7);
        assert!((g.spacing_m - m.spacing_m).abs() < 1e-7);
        assert!(
            g.heading_rad < -0.1,
            "rows turning left: robot turned right, {g:?}"
        );
        assert_eq!(scan.mirrored().points_xyz_m, vec![[1.0, 0.2, 0.5]]);
        assert_eq!(scan.mirrored().mirrored().points_xy_m, scan.points_xy_m);
    }

    #[test]
    fn the_split_keeps_blocks_together_and_is_fixed_by_its_seed() {
        let a: Vec<Split> = (0..4000).map(|i| split_of(i, 100, 0.2, 1)).collect();
        for block in a.chunks(100) {
            assert!(block.iter().all(|s| *s == block[0]));
        }
        let val = a.iter().filter(|s| **s == Split::Validation).count();
        assert!((400..1400).contains(&val), "{val} of 4000 validation");
        let b: Vec<Split> = (0..4000).map(|i| split_of(i, 100, 0.2, 2)).collect();
        assert_ne!(a, b);
        assert_eq!(
            a,
            (0..4000)
                .map(|i| split_of(i, 100, 0.2, 1))
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_scans_file_round_trips_and_a_bad_line_is_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("s.jsonl");
        let scan = LabelledScan {
            id: "x/1".into(),
            split: Split::Validation,
            points_xy_m: vec![[0.5, 0.25], [1.0, -0.5]],
            points_xyz_m: Vec::new(),
            left_row: line([0.0, 0.4], [1.0, 0.4]),
            right_row: line([0.0, -0.4], [1.0, -0.4]),
        };
        write_jsonl(&p, &[scan.clone(), scan.mirrored()]).expect("write");
        assert_eq!(
            read_jsonl(&p).expect("read"),
            vec![scan.clone(), scan.mirrored()]
        );
        let mut text = std::fs::read_to_string(&p).expect("read");
        text.push_str("{\"id\": 3}\n");
        std::fs::write(&p, text).expect("write");
        let e = read_jsonl(&p).expect_err("bad line").to_string();
        assert!(e.contains(":3: not a labelled scan"), "{e}");
    }
}
