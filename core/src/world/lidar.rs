//! A 2D multi-channel LiDAR emulation: the thesis' simulated sensor, matched to the Mid-360 by
//! field of view and channel count.
//!
//! Each channel is a fan of `beams_per_channel` rays over `fov_rad`, centred on the robot's
//! heading, starting `height_m` above the ground and tilted by `elevation_rad` (0: a
//! horizontal plane), so along a ray at range t the height is `h + t·tan(el)`. A ray returns
//! the nearest point where it enters a cylinder below that cylinder's top, or where it meets
//! the ground (downward channels), within `max_range_m`; otherwise nothing (as a real lidar
//! reports no point). Ranges then get Gaussian noise and independent dropout. The geometry is
//! an angular z-buffer over the circles within reach ([`zbuffer`]): all channels of one
//! azimuth share one exact ray–circle entry per circle that can touch it.
//!
//! Output points are in the lidar frame (origin `lidar_height_m` above base_link's ground
//! point, axes as base_link's: the mount is assumed level and forward), ready for
//! [`GridBuilder::build_from_points`](crate::grid::GridBuilder::build_from_points) with
//! `lidar_extrinsic.translation_m = [0, 0, lidar_height_m]`.
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::field::Pose2;
use super::index::CircleIndex;
use crate::settings_error::{finite, positive_finite, SettingsError};

/// Most channels accepted (the per-channel constants live on the stack).
pub const MAX_LIDAR_CHANNELS: usize = 16;

/// One channel: a fan of rays from a height, at an elevation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarChannel {
    /// Height of the rays' origin above the ground, m.
    pub height_m: f64,
    /// Elevation, rad (negative: toward the ground), |el| < π/2.
    pub elevation_rad: f64,
}

impl Default for LidarChannel {
    fn default() -> Self {
        Self {
            height_m: 0.45,
            elevation_rad: 0.0,
        }
    }
}

/// LiDAR emulation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarSettings {
    /// Horizontal field of view, rad, centred on the heading, in (0, 2π]. Default 2π (the
    /// Mid-360's 360°).
    pub fov_rad: f64,
    /// Rays per channel, 1..=4096. Default 180 (2° apart over 360°).
    pub beams_per_channel: u32,
    /// The channels. Default three horizontal planes at 0.25, 0.60 and 1.00 m, one in each
    /// default grid band (stems, canopy, tall canopy).
    pub channels: Vec<LidarChannel>,
    /// Height of the lidar frame's origin above the ground, m; must equal the grid's
    /// `lidar_extrinsic.translation_m[2]`. Default 0.45 (the grid's default).
    pub lidar_height_m: f64,
    /// Farthest return, m. Default 4.0 (beyond the default 3.2 m grid's corners).
    pub max_range_m: f64,
    /// Standard deviation of the Gaussian range noise, m. Default 0.01.
    pub range_noise_std_m: f64,
    /// Probability that a return is lost, in [0, 1). Default 0.
    pub dropout_probability: f64,
}

impl Default for LidarSettings {
    fn default() -> Self {
        Self {
            fov_rad: std::f64::consts::TAU,
            beams_per_channel: 180,
            channels: [0.25, 0.60, 1.00]
                .map(|height_m| LidarChannel {
                    height_m,
                    elevation_rad: 0.0,
                })
                .to_vec(),
            lidar_height_m: 0.45,
            max_range_m: 4.0,
            range_noise_std_m: 0.01,
            dropout_probability: 0.0,
        }
    }
}

impl LidarSettings {
    /// Livox Mid-360 rays per 10 Hz scan: its 200,000 points/s.
    pub const MID360_RAYS: u32 = 20_000;

    /// A Livox Mid-360 as far as this emulation can draw one: 360° by −7° to +52° of
    /// elevation (the Mid-360's field of view) from 0.45 m above the ground, 40 m range (its
    /// range at 10% reflectivity), 16 channels (the most here) evenly over the elevations
    /// with 1,250 beams each: [`MID360_RAYS`](Self::MID360_RAYS) rays per scan. The scan
    /// pattern is not the Mid-360's non-repetitive one. With
    /// [`points_with_misses`](LidarEmulator::points_with_misses) every ray is a point, as the
    /// Livox driver publishes every point of every packet (a ray without a return at the
    /// origin).
    pub fn mid360() -> Self {
        const CHANNELS: u32 = 16;
        let (lo, hi) = ((-7.0f64).to_radians(), 52.0f64.to_radians());
        Self {
            fov_rad: std::f64::consts::TAU,
            beams_per_channel: Self::MID360_RAYS / CHANNELS,
            channels: (0..CHANNELS)
                .map(|i| LidarChannel {
                    height_m: 0.45,
                    elevation_rad: lo + (hi - lo) * f64::from(i) / f64::from(CHANNELS - 1),
                })
                .collect(),
            lidar_height_m: 0.45,
            max_range_m: 40.0,
            range_noise_std_m: 0.01,
            dropout_probability: 0.0,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if !(self.fov_rad.is_finite()
            && self.fov_rad > 0.0
            && self.fov_rad <= std::f64::consts::TAU)
        {
            return Err(SettingsError::new(
                "fov_rad",
                format!("must be in (0, 2π], found {}", self.fov_rad),
            ));
        }
        if self.beams_per_channel == 0 || self.beams_per_channel > 4096 {
            return Err(SettingsError::new(
                "beams_per_channel",
                format!("must be in 1..=4096, found {}", self.beams_per_channel),
            ));
        }
        if self.channels.is_empty() || self.channels.len() > MAX_LIDAR_CHANNELS {
            return Err(SettingsError::new(
                "channels",
                format!(
                    "must hold 1..={MAX_LIDAR_CHANNELS} channels, found {}",
                    self.channels.len()
                ),
            ));
        }
        for (i, c) in self.channels.iter().enumerate() {
            finite(&format!("channels[{i}].height_m"), c.height_m)?;
            if !(c.elevation_rad.is_finite() && c.elevation_rad.abs() < 1.5) {
                return Err(SettingsError::new(
                    format!("channels[{i}].elevation_rad"),
                    format!("must be finite with |el| < 1.5, found {}", c.elevation_rad),
                ));
            }
        }
        finite("lidar_height_m", self.lidar_height_m)?;
        positive_finite("max_range_m", self.max_range_m)?;
        if !(self.range_noise_std_m.is_finite() && self.range_noise_std_m >= 0.0) {
            return Err(SettingsError::new(
                "range_noise_std_m",
                format!("must be finite and >= 0, found {}", self.range_noise_std_m),
            ));
        }
        if !(0.0..1.0).contains(&self.dropout_probability) {
            return Err(SettingsError::new(
                "dropout_probability",
                format!("must be in [0, 1), found {}", self.dropout_probability),
            ));
        }
        Ok(())
    }
}

/// The emulator: settings plus the per-beam and per-channel constants.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarEmulator {
    settings: LidarSettings,
    /// (cos, sin) of each beam's azimuth in the lidar frame.
    beam_dirs: Vec<(f64, f64)>,
    /// Azimuth of beam 0, rad; beam `i` is at `start_rad + i · spacing_rad`.
    start_rad: f64,
    /// Azimuth step between neighbouring beams, rad.
    spacing_rad: f64,
    tan_el: Vec<f64>,
    /// Range at which each channel meets the ground, ∞ if it never does.
    ground_range_m: Vec<f64>,
}

impl LidarEmulator {
    /// Checks `settings` and precomputes the beam directions.
    pub fn new(settings: LidarSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let n = settings.beams_per_channel as usize;
        let full = (settings.fov_rad - std::f64::consts::TAU).abs() < 1e-12;
        // Over 360° the first and last beams must not coincide; over a partial fan both edges
        // are covered.
        let spacing = if full || n == 1 {
            settings.fov_rad / n as f64
        } else {
            settings.fov_rad / (n - 1) as f64
        };
        let start = if n == 1 { 0.0 } else { -0.5 * settings.fov_rad };
        let beam_dirs = (0..n)
            .map(|i| {
                let (s, c) = (start + i as f64 * spacing).sin_cos();
                (c, s)
            })
            .collect();
        let tan_el = settings
            .channels
            .iter()
            .map(|c| c.elevation_rad.tan())
            .collect();
        let ground_range_m = settings
            .channels
            .iter()
            .map(|c| {
                let t = c.elevation_rad.tan();
                if t < 0.0 && c.height_m > 0.0 {
                    -c.height_m / t
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        Ok(Self {
            settings,
            beam_dirs,
            start_rad: start,
            spacing_rad: spacing,
            tan_el,
            ground_range_m,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &LidarSettings {
        &self.settings
    }

    /// Azimuth of beam `i` in the lidar frame, rad.
    pub fn beam_azimuth_rad(&self, i: usize) -> Option<f64> {
        self.beam_dirs.get(i).map(|(c, s)| s.atan2(*c))
    }

    /// Returns per channel and beam, `ranges[c · beams + b]`, m, `f32::INFINITY` where there is
    /// none, for the robot at `pose` in the world of `index`. Noise and dropout are drawn from
    /// `rng` in a fixed order (channel-major), so a seed fixes the scan.
    pub fn scan_ranges<R: Rng + ?Sized>(
        &self,
        index: &CircleIndex,
        pose: &Pose2,
        rng: &mut R,
        ranges: &mut Vec<f32>,
    ) {
        let s = &self.settings;
        let (nc, nb) = (s.channels.len(), self.beam_dirs.len());
        ranges.clear();
        ranges.resize(nc * nb, f32::INFINITY);
        self.cast_geometry(index, pose, ranges);
        let max_range = s.max_range_m;
        // Noise and dropout after the geometry, channel-major, so the draws do not depend on
        // the order the circles were visited in.
        let (sigma, p_drop) = (s.range_noise_std_m, s.dropout_probability);
        if sigma > 0.0 || p_drop > 0.0 {
            for r in ranges.iter_mut().filter(|r| r.is_finite()) {
                if p_drop > 0.0 && rng.random::<f64>() < p_drop {
                    *r = f32::INFINITY;
                    continue;
                }
                if sigma > 0.0 {
                    let n: f64 = rng.sample(StandardNormal);
                    let noisy = f64::from(*r) + sigma * n;
                    *r = if noisy > 0.0 && noisy <= max_range {
                        noisy as f32
                    } else {
                        f32::INFINITY
                    };
                }
            }
        }
    }

    /// Appends the points of `ranges` (from [`scan_ranges`](Self::scan_ranges)) in the lidar
    /// frame to `points`.
    pub fn points_from_ranges(&self, ranges: &[f32], points: &mut Vec<[f32; 3]>) {
        let nb = self.beam_dirs.len();
        // Every slot is written and only returns advance `n`: no branch on whether a beam
        // returned, which is unpredictable among stems.
        let mut n = points.len();
        points.resize(n + ranges.len().min(nb * self.tan_el.len()), [0.0; 3]);
        for (c, ch) in self.settings.channels.iter().enumerate() {
            let z0 = ch.height_m - self.settings.lidar_height_m;
            let tan = self.tan_el[c];
            let Some(rs) = ranges.get(c * nb..(c + 1) * nb) else {
                break;
            };
            for (&(bc, bs), &r) in self.beam_dirs.iter().zip(rs) {
                let r64 = f64::from(r);
                points[n] = [
                    (r64 * bc) as f32,
                    (r64 * bs) as f32,
                    (z0 + r64 * tan) as f32,
                ];
                n += usize::from(r.is_finite());
            }
        }
        points.truncate(n);
    }

    /// Like [`points_from_ranges`](Self::points_from_ranges), but every ray is a point (cleared
    /// first): a ray without a return is `[0, 0, 0]`, as a Livox lidar reports it, so a scan
    /// has `channels × beams_per_channel` points. The grid drops them (`BuildStats::zero`).
    pub fn points_with_misses(&self, ranges: &[f32], points: &mut Vec<[f32; 3]>) {
        let nb = self.beam_dirs.len();
        points.clear();
        for (c, ch) in self.settings.channels.iter().enumerate() {
            let z0 = ch.height_m - self.settings.lidar_height_m;
            let tan = self.tan_el[c];
            let Some(rs) = ranges.get(c * nb..(c + 1) * nb) else {
                break;
            };
            points.extend(self.beam_dirs.iter().zip(rs).map(|(&(bc, bs), &r)| {
                if r.is_finite() {
                    let r64 = f64::from(r);
                    [
                        (r64 * bc) as f32,
                        (r64 * bs) as f32,
                        (z0 + r64 * tan) as f32,
                    ]
                } else {
                    [0.0; 3]
                }
            }));
        }
    }

    /// One scan as lidar-frame points (cleared first); `ranges` is scratch space.
    pub fn scan<R: Rng + ?Sized>(
        &self,
        index: &CircleIndex,
        pose: &Pose2,
        rng: &mut R,
        ranges: &mut Vec<f32>,
        points: &mut Vec<[f32; 3]>,
    ) {
        self.scan_ranges(index, pose, rng, ranges);
        points.clear();
        self.points_from_ranges(ranges, points);
    }
}

mod zbuffer;

#[cfg(test)]
mod tests;
