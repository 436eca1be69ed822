//! The built grid: per height band, a hit count per cell, and its exports.
//!
//! Layout everywhere (counts, observation tensor, exported message): band-major, then
//! row-major with x fastest — index `band·cells_y·cells_x + iy·cells_x + ix` — which is
//! `nav_msgs/OccupancyGrid`'s order (x = column, y = row, cell (0, 0) at `info.origin`) and a
//! `[bands, cells_y, cells_x]` (C, H, W) tensor for the policy.
use phantom_msgs::{MapMetaData, OccupancyGrid, Point, Pose, Quaternion};

use super::error::GridError;
use super::settings::GridSettings;
use crate::time::time_from_ns;

/// What a build did with the points it was given: the counts a node publishes as
/// diagnostics (a sudden rise of `non_finite` or `self_filtered` means a sensor or mount
/// problem).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BuildStats {
    /// Points offered.
    pub points_in: u64,
    /// Dropped: a NaN or infinite coordinate.
    pub non_finite: u64,
    /// Dropped: exactly (0, 0, 0), the Livox driver's "no return".
    pub zero: u64,
    /// Dropped: nearer than `min_range_m` or farther than `max_range_m`.
    pub out_of_range: u64,
    /// Dropped: inside the self-filter box.
    pub self_filtered: u64,
    /// Dropped: outside the grid's x/y extent.
    pub outside_grid: u64,
    /// Dropped: inside the grid but in no height band.
    pub outside_bands: u64,
    /// Counted in at least one band.
    pub inserted: u64,
}

/// Which channel(s) to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// One height band, by index into `height_bands_m`.
    Band(usize),
    /// Per cell, the maximum over all bands (the "anything there" view for RViz).
    MaxOverBands,
}

/// A multi-channel robot-centric occupancy grid: hit counts per height band and cell.
#[derive(Debug, Clone, PartialEq)]
pub struct BandGrid {
    pub(super) counts: Vec<u16>,
    pub(super) cells_x: usize,
    pub(super) cells_y: usize,
    pub(super) bands: usize,
    pub(super) resolution_m: f64,
    pub(super) origin_x_m: f64,
    pub(super) origin_y_m: f64,
    pub(super) hits_saturation: u16,
    pub(super) frame_id: String,
    pub(super) stamp_ns: u64,
    pub(super) stats: BuildStats,
}

impl BandGrid {
    pub(super) fn new(s: &GridSettings) -> Self {
        let bands = s.height_bands_m.len();
        Self {
            counts: vec![0; bands * s.cells_per_channel()],
            cells_x: s.cells_x as usize,
            cells_y: s.cells_y as usize,
            bands,
            resolution_m: s.resolution_m,
            origin_x_m: s.origin_x_m,
            origin_y_m: s.origin_y_m,
            hits_saturation: s.hits_saturation,
            frame_id: s.frame_id.clone(),
            stamp_ns: 0,
            stats: BuildStats::default(),
        }
    }

    pub(super) fn clear(&mut self, stamp_ns: u64) {
        self.counts.fill(0);
        self.stamp_ns = stamp_ns;
        self.stats = BuildStats::default();
    }

    /// Cells along x.
    pub fn cells_x(&self) -> usize {
        self.cells_x
    }

    /// Cells along y.
    pub fn cells_y(&self) -> usize {
        self.cells_y
    }

    /// Height bands (channels).
    pub fn bands(&self) -> usize {
        self.bands
    }

    /// Stamp of the scan the grid was built from, ns.
    pub fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }

    /// What the last build did with its points.
    pub fn stats(&self) -> &BuildStats {
        &self.stats
    }

    /// Hits of band `band`, row-major (x fastest); `None` past the last band.
    pub fn channel(&self, band: usize) -> Option<&[u16]> {
        let n = self.cells_x * self.cells_y;
        self.counts.get(band * n..(band + 1) * n)
    }

    /// All hit counts, band-major.
    pub fn counts(&self) -> &[u16] {
        &self.counts
    }

    /// Hits of band `band` in cell (`ix`, `iy`); `None` outside the grid.
    pub fn hits(&self, band: usize, ix: usize, iy: usize) -> Option<u16> {
        if ix >= self.cells_x || iy >= self.cells_y {
            return None;
        }
        self.channel(band)?.get(iy * self.cells_x + ix).copied()
    }

    /// Cell (`ix`, `iy`) holding the grid-frame point (`x_m`, `y_m`), if inside the grid.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let fx = (x_m - self.origin_x_m) / self.resolution_m;
        let fy = (y_m - self.origin_y_m) / self.resolution_m;
        // Written so that NaN fails the test too.
        if fx >= 0.0 && fy >= 0.0 && fx < self.cells_x as f64 && fy < self.cells_y as f64 {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }

    /// Centre of cell (`ix`, `iy`) in the grid frame, m.
    pub fn cell_centre(&self, ix: usize, iy: usize) -> [f64; 2] {
        [
            self.origin_x_m + (ix as f64 + 0.5) * self.resolution_m,
            self.origin_y_m + (iy as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Centres of the cells with at least `min_hits` hits in any band, grid frame, m (x
    /// fastest, then y): "something is there", whatever its height.
    pub fn occupied_centres(&self, min_hits: u16) -> impl Iterator<Item = [f64; 2]> + '_ {
        let n = self.cells_x * self.cells_y;
        (0..n).filter_map(move |i| {
            let hit = (0..self.bands).any(|b| self.counts[b * n + i] >= min_hits.max(1));
            hit.then(|| self.cell_centre(i % self.cells_x, i / self.cells_x))
        })
    }

    /// The far edge of the grid ahead of the robot (largest x), m.
    pub fn front_m(&self) -> f64 {
        self.origin_x_m + self.cells_x as f64 * self.resolution_m
    }

    /// Length of the observation tensor: bands × cells_y × cells_x.
    pub fn observation_len(&self) -> usize {
        self.counts.len()
    }

    /// Writes the observation tensor `[bands, cells_y, cells_x]`: per cell
    /// `min(hits, hits_saturation) / hits_saturation`, in 0..=1.
    pub fn write_observation(&self, out: &mut [f32]) -> Result<(), GridError> {
        if out.len() != self.counts.len() {
            return Err(GridError::ObservationLength {
                expected: self.counts.len(),
                found: out.len(),
            });
        }
        let sat = self.hits_saturation;
        let inv = 1.0 / f32::from(sat);
        for (o, &c) in out.iter_mut().zip(&self.counts) {
            *o = f32::from(c.min(sat)) * inv;
        }
        Ok(())
    }

    /// Fills `msg` with one channel (or the max over bands) as occupancy 0..=100
    /// (`100·min(hits, hits_saturation)/hits_saturation`, rounded), reusing its buffer. The
    /// grid frame has no unknown cells: a cell with no return is free (0). `header.frame_id` is
    /// the settings' `frame_id`, the stamp the scan's.
    pub fn write_occupancy_msg(
        &self,
        channel: Channel,
        msg: &mut OccupancyGrid,
    ) -> Result<(), GridError> {
        let n = self.cells_x * self.cells_y;
        let sat = u32::from(self.hits_saturation);
        let percent = |c: u16| ((u32::from(c).min(sat) * 100 + sat / 2) / sat) as i8;
        msg.data.clear();
        match channel {
            Channel::Band(band) => {
                let counts = self.channel(band).ok_or(GridError::NoSuchBand {
                    band,
                    bands: self.bands,
                })?;
                msg.data.extend(counts.iter().map(|&c| percent(c)));
            }
            Channel::MaxOverBands => {
                msg.data.resize(n, 0);
                for band in self.counts.chunks_exact(n) {
                    for (d, &c) in msg.data.iter_mut().zip(band) {
                        *d = (*d).max(percent(c));
                    }
                }
            }
        }
        let stamp = time_from_ns(self.stamp_ns);
        msg.header.stamp = stamp;
        msg.header.frame_id.clear();
        msg.header.frame_id.push_str(&self.frame_id);
        msg.info = MapMetaData {
            map_load_time: stamp,
            resolution: self.resolution_m as f32,
            width: self.cells_x as u32,
            height: self.cells_y as u32,
            origin: Pose {
                position: Point {
                    x: self.origin_x_m,
                    y: self.origin_y_m,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        };
        Ok(())
    }

    /// [`Self::write_occupancy_msg`] into a new message.
    pub fn to_occupancy_msg(&self, channel: Channel) -> Result<OccupancyGrid, GridError> {
        let mut msg = OccupancyGrid::default();
        self.write_occupancy_msg(channel, &mut msg)?;
        Ok(msg)
    }
}
