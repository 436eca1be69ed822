//! The geometry of a scan as an angular z-buffer.
//!
//! Marching every beam through the index costs 15–30 cells per beam among thin stems. Here each
//! circle within reach is visited once instead: from the lidar at distance d, a circle of
//! radius r at bearing φ can only meet the beams whose azimuth a has |a − φ| ≤ α = asin(r/d)
//! (modulo 2π), which for a stem is 0–2 beams. Only those beams get the exact entry distance
//! ([`Circle::ray_entry`]); per channel the nearest entry below the circle's top (and above the
//! ground) wins, in the channel-major `ranges` array that is the z-buffer.
//!
//! Exactness: the beam set is a superset of the beams that can hit — α is over-estimated by
//! tan α = r/√(d² − r²) (capped at π/2: a ray hits only circles ahead), and the interval is
//! widened by [`MARGIN_RAD`], far above the rounding of the bearing and of the entry test — and
//! the entry comes from the same formula a brute-force cast uses, so the ranges are the
//! brute-force ranges. Storing the nearest entry as f32 is exact too: rounding is monotone, so
//! the nearest rounded entry is the rounded nearest entry.
use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::super::circle::Circle;
use super::super::field::Pose2;
use super::super::index::CircleIndex;
use super::{LidarEmulator, MAX_LIDAR_CHANNELS};

/// Largest error of [`bearing_rad`], rad (checked by a test against `atan2`).
const BEARING_ERROR_RAD: f64 = 1.2e-5;

/// Widening of each circle's angular interval, rad: the bearing's error, plus 1e-6 rad for the
/// entry test, whose rounding accepts beams at most ~1e-8 rad beyond α. It loses no hit and
/// costs an extra entry test only when a beam is within ~1e-5 rad of a circle's silhouette.
const MARGIN_RAD: f64 = BEARING_ERROR_RAD + 1e-6;

/// Circles per block of the two-pass loop (two small arrays on the stack).
const CHUNK: usize = 64;

/// `atan2(y, x)` to within [`BEARING_ERROR_RAD`], in [−π, π]: the bearing only picks the beams
/// to test (the range comes from the exact entry), and `f64::atan2` was most of a scan's time.
/// Octant reduction, then Abramowitz & Stegun 4.4.49 (|error| ≤ 1e-5 on [0, 1]).
#[inline(always)]
fn bearing_rad(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    // Both zero (a circle centred on the lidar, which the caller treats apart): t = 0.
    let t = lo / hi.max(f64::MIN_POSITIVE);
    let t2 = t * t;
    let p = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    let a = if ay > ax { FRAC_PI_2 - p } else { p };
    let a = if x < 0.0 { PI - a } else { a };
    // −0.0 gives −π for π: the same direction.
    a.copysign(y)
}

impl LidarEmulator {
    /// Writes the noiseless ranges of the robot at `pose` into `ranges` (channel-major, length
    /// channels × beams, every entry `f32::INFINITY` on entry).
    pub(super) fn cast_geometry(&self, index: &CircleIndex, pose: &Pose2, ranges: &mut [f32]) {
        let s = &self.settings;
        let nc = s.channels.len();
        let nb = self.beam_dirs.len();
        if nb == 0 || ranges.len() < nc * nb {
            return;
        }
        let max_range = s.max_range_m;
        let mut heights = [0.0f64; MAX_LIDAR_CHANNELS];
        let mut tans = [0.0f64; MAX_LIDAR_CHANNELS];
        for c in 0..nc {
            heights[c] = s.channels[c].height_m;
            tans[c] = self.tan_el[c];
            let g = self.ground_range_m[c];
            if g <= max_range {
                ranges[c * nb..(c + 1) * nb].fill(g as f32);
            }
        }
        let (ox, oy) = (pose.x_m, pose.y_m);
        let (sin, cos) = pose.theta_rad.sin_cos();
        let inv_spacing = 1.0 / self.spacing_rad;
        // One turn in beam units (= beams for a full circle); a bearing u and u ± period name
        // the same direction.
        let period = TAU * inv_spacing;
        let margin = MARGIN_RAD * inv_spacing;
        let last = (nb - 1) as f64;
        // A centre farther than max range + radius has its entry beyond max range.
        let reach = (max_range + index.max_radius_m()) * (1.0 + 1e-9);
        // The exact entry of `circle` on beam k, kept per channel where it is the nearest yet.
        let mut test_beam = |circle: &Circle, k: usize| {
            let (bc, bs) = self.beam_dirs[k];
            let (dx, dy) = (cos * bc - sin * bs, sin * bc + cos * bs);
            let Some(t) = circle.ray_entry(ox, oy, dx, dy) else {
                return;
            };
            if t > max_range {
                return;
            }
            let tf = t as f32;
            for c in 0..nc {
                let z = heights[c] + t * tans[c];
                let slot = &mut ranges[c * nb + k];
                if z >= 0.0 && z < circle.height_m && tf < *slot {
                    *slot = tf;
                }
            }
        };
        // The beams of the interval [lo, hi] (beam units), clipped to the fan.
        let mut test_beams = |circle: &Circle, lo: f64, hi: f64| {
            if hi < 0.0 || lo > last {
                return;
            }
            // Both ends are in [0, last] here, where truncation is floor.
            let lo = lo.max(0.0);
            let k0 = lo as usize + usize::from(((lo as usize) as f64) < lo);
            let k1 = (hi.min(last) as usize).min(nb - 1);
            (k0..=k1).for_each(|k| test_beam(circle, k));
        };
        let mut us = [0.0f64; CHUNK];
        let mut ws = [0.0f64; CHUNK];
        let mut k0s = [0.0f64; CHUNK];
        let mut k1s = [0.0f64; CHUNK];
        index.for_each_run_in_disc(ox, oy, reach, |run| {
            for start in (0..run.len()).step_by(CHUNK) {
                let m = CHUNK.min(run.len() - start);
                let (xs, ys, rs) = (
                    &run.x_m[start..start + m],
                    &run.y_m[start..start + m],
                    &run.radius_m[start..start + m],
                );
                // Pass 1, branch-free over the columns so that it vectorizes: each circle's
                // bearing u and half-width w in beam units (w = ∞ when its edge passes
                // through the lidar, w < 0 when it is out of reach or around the lidar), and
                // the beams k0..=k1 of [u − w, u + w] within the fan.
                for j in 0..m {
                    let (cx, cy, r) = (xs[j] - ox, ys[j] - oy, rs[j]);
                    let (d2, r2) = (cx * cx + cy * cy, r * r);
                    let lim = (max_range + r) * (1.0 + 1e-9);
                    let h2 = d2 - r2;
                    let half = (r / h2.max(f64::MIN_POSITIVE).sqrt()).min(FRAC_PI_2);
                    let (lx, ly) = (cos * cx + sin * cy, cos * cy - sin * cx);
                    let u = (bearing_rad(ly, lx) - self.start_rad) * inv_spacing;
                    let w = if h2 > 0.0 {
                        half * inv_spacing + margin
                    } else {
                        f64::INFINITY
                    };
                    let in_reach = d2 <= lim * lim && d2 >= r2;
                    let (lo, hi) = (
                        (u - w).max(0.0).min(last + 1.0),
                        (u + w).max(-1.0).min(last),
                    );
                    let (a, b) = (round_small(lo), round_small(hi));
                    us[j] = u;
                    ws[j] = if in_reach { w } else { -1.0 };
                    k0s[j] = if a < lo { a + 1.0 } else { a };
                    k1s[j] = if b > hi { b - 1.0 } else { b };
                }
                // Pass 2: the few circles that cover a beam.
                for j in 0..m {
                    let (u, w) = (us[j], ws[j]);
                    // Out of reach (or NaN from a NaN circle).
                    if w.is_nan() || w < 0.0 {
                        continue;
                    }
                    let (lo, hi) = (u - w, u + w);
                    let wraps = lo <= 0.0 || hi >= last;
                    if !wraps && k0s[j] > k1s[j] {
                        continue;
                    }
                    let circle = Circle {
                        x_m: xs[j],
                        y_m: ys[j],
                        radius_m: rs[j],
                        height_m: run.height_m[start + j],
                    };
                    if !wraps {
                        test_beams(&circle, k0s[j], k1s[j]);
                    } else if w == f64::INFINITY {
                        // The lidar on the circle's edge touches it at range 0 over half a
                        // turn.
                        test_beams(&circle, 0.0, last);
                    } else {
                        // u lies in [−period/2, period] and w ≤ period/4 + margin: the
                        // interval can reach the fan from the next turn down when it starts
                        // before beam 0, or from the turn above when it ends past the last.
                        test_beams(&circle, lo, hi);
                        if lo <= 0.0 {
                            test_beams(&circle, lo + period, hi + period);
                        }
                        if hi >= last {
                            test_beams(&circle, lo - period, hi - period);
                        }
                    }
                }
            }
        });
    }
}

/// `x` rounded to an integer (ties to even), for |x| < 2⁵¹: adding 1.5·2⁵² leaves no fraction
/// bits. Unlike `f64::round` it is not a libm call on baseline x86-64, and it vectorizes.
#[inline(always)]
fn round_small(x: f64) -> f64 {
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    (x + SHIFT) - SHIFT
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bearing is within its stated error of `atan2` all round, on the axes, the diagonals
    /// and at the origin.
    #[test]
    fn bearing_is_within_its_error_of_atan2() {
        let mut worst = 0.0f64;
        let n = 200_000;
        for i in 0..=n {
            let a = -PI + TAU * f64::from(i) / f64::from(n);
            for d in [1e-3, 1.0, 7.5] {
                let (y, x) = (d * a.sin(), d * a.cos());
                let mut e = (bearing_rad(y, x) - y.atan2(x)).abs();
                // ±π name the same direction.
                e = e.min((e - TAU).abs());
                worst = worst.max(e);
            }
        }
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
        ] {
            let e = (bearing_rad(y, x) - f64::atan2(y, x)).abs();
            worst = worst.max(e.min((e - TAU).abs()));
        }
        assert!(worst <= BEARING_ERROR_RAD, "worst error {worst}");
        assert!(
            worst > 0.5 * BEARING_ERROR_RAD,
            "the bound is loose: {worst}"
        );
        assert_eq!(bearing_rad(0.0, 0.0), 0.0);
    }
}
