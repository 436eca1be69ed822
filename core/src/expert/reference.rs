//! The reference path the NMPC tracks: a waypoint polyline sampled at equal arc length.
//!
//! Samples are `spacing = v_ref·dt` apart along the polyline, so consecutive horizon stages
//! ask to advance `v_ref·dt`; each carries the heading of its segment (unwrapped along the
//! path, so it is continuous) and the speed `v_ref`, except the last sample (the last
//! waypoint), whose speed is 0. A horizon window starts at the sample closest to the robot,
//! searched forward from the previous one (so a path that crosses itself is followed in
//! order) and is padded past the end with the last sample.
use std::f64::consts::TAU;

/// One sample of the reference path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefPoint {
    /// Position x, m.
    pub x_m: f64,
    /// Position y, m.
    pub y_m: f64,
    /// Heading of the path here, rad (continuous along the path, not wrapped).
    pub theta_rad: f64,
    /// Reference speed here, m/s.
    pub v_m_s: f64,
}

/// Why a waypoint list cannot make a path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// Fewer than two distinct consecutive waypoints: no direction to follow.
    #[error("a path needs at least two distinct waypoints, found {distinct}")]
    TooFewWaypoints {
        /// Distinct waypoints found.
        distinct: usize,
    },
    /// A waypoint coordinate is NaN or infinite.
    #[error("waypoint {index} is not finite")]
    NonFinite {
        /// Its index in the list.
        index: usize,
    },
    /// The spacing or speed is not finite and positive.
    #[error("spacing {spacing_m} m and speed {v_ref_m_s} m/s must be finite and > 0")]
    BadSampling {
        /// The spacing asked, m.
        spacing_m: f64,
        /// The speed asked, m/s.
        v_ref_m_s: f64,
    },
}

/// A sampled reference path.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferencePath {
    points: Vec<RefPoint>,
}

/// Waypoints closer than this to the previous one are dropped as duplicates, m.
const DUPLICATE_M: f64 = 1e-9;

impl ReferencePath {
    /// Samples the polyline through `waypoints` (`[x_m, y_m]`) every `spacing_m`, at
    /// `v_ref_m_s`.
    pub fn from_waypoints(
        waypoints: &[[f64; 2]],
        spacing_m: f64,
        v_ref_m_s: f64,
    ) -> Result<Self, ReferenceError> {
        if !(spacing_m.is_finite() && spacing_m > 0.0 && v_ref_m_s.is_finite() && v_ref_m_s > 0.0) {
            return Err(ReferenceError::BadSampling {
                spacing_m,
                v_ref_m_s,
            });
        }
        let mut wp: Vec<[f64; 2]> = Vec::with_capacity(waypoints.len());
        for (index, w) in waypoints.iter().enumerate() {
            if !(w[0].is_finite() && w[1].is_finite()) {
                return Err(ReferenceError::NonFinite { index });
            }
            if wp
                .last()
                .is_none_or(|p| (w[0] - p[0]).hypot(w[1] - p[1]) > DUPLICATE_M)
            {
                wp.push(*w);
            }
        }
        if wp.len() < 2 {
            return Err(ReferenceError::TooFewWaypoints { distinct: wp.len() });
        }
        let mut points = Vec::new();
        let mut heading_prev: Option<f64> = None;
        // Arc length still to go before the next sample, carried across segments.
        let mut to_next = 0.0;
        for seg in wp.windows(2) {
            let (dx, dy) = (seg[1][0] - seg[0][0], seg[1][1] - seg[0][1]);
            let len = dx.hypot(dy);
            let raw = dy.atan2(dx);
            let heading = match heading_prev {
                None => raw,
                Some(h) => h + wrap(raw - h),
            };
            heading_prev = Some(heading);
            let mut s = to_next;
            while s < len {
                points.push(RefPoint {
                    x_m: seg[0][0] + dx * s / len,
                    y_m: seg[0][1] + dy * s / len,
                    theta_rad: heading,
                    v_m_s: v_ref_m_s,
                });
                s += spacing_m;
            }
            to_next = s - len;
        }
        let last = wp[wp.len() - 1];
        let heading = heading_prev.unwrap_or(0.0);
        if points
            .last()
            .is_some_and(|p| (p.x_m - last[0]).hypot(p.y_m - last[1]) < 0.25 * spacing_m)
        {
            points.pop();
        }
        points.push(RefPoint {
            x_m: last[0],
            y_m: last[1],
            theta_rad: heading,
            v_m_s: 0.0,
        });
        Ok(Self { points })
    }

    /// The samples, in path order.
    pub fn points(&self) -> &[RefPoint] {
        &self.points
    }

    /// Index of the sample closest to `(x_m, y_m)` among `from ..= from + lookahead` (the
    /// first of equals).
    pub fn project(&self, x_m: f64, y_m: f64, from: usize, lookahead: usize) -> usize {
        let last = self.points.len() - 1;
        let from = from.min(last);
        let to = from.saturating_add(lookahead).min(last);
        let mut best = from;
        let mut best_d2 = f64::INFINITY;
        for (i, p) in self.points[from..=to].iter().enumerate() {
            let d2 = (p.x_m - x_m).powi(2) + (p.y_m - y_m).powi(2);
            if d2 < best_d2 {
                best_d2 = d2;
                best = from + i;
            }
        }
        best
    }

    /// Writes the `len` samples from `start` into `out` (padded with the last one), their
    /// headings shifted by the multiple of 2π that brings the first nearest to `theta_near_rad`.
    pub fn window(&self, start: usize, len: usize, theta_near_rad: f64, out: &mut Vec<RefPoint>) {
        out.clear();
        let last = self.points.len() - 1;
        let first = self.points[start.min(last)].theta_rad;
        let shift = TAU * ((theta_near_rad - first) / TAU).round();
        for k in 0..len {
            let mut p = self.points[(start + k).min(last)];
            p.theta_rad += shift;
            out.push(p);
        }
    }
}

/// `a` wrapped into (−π, π].
pub(crate) fn wrap(a: f64) -> f64 {
    let w = a - TAU * (a / TAU).round();
    if w <= -std::f64::consts::PI {
        w + TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_evenly_spaced_and_end_at_rest() {
        let p = ReferencePath::from_waypoints(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], 0.12, 0.6)
            .expect("path");
        let pts = p.points();
        for w in pts.windows(2).take(pts.len() - 2) {
            let d = (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m);
            // Across the corner the chord is shorter than the arc length.
            assert!(d <= 0.12 + 1e-12 && d > 0.08, "spacing {d}");
        }
        let end = pts[pts.len() - 1];
        assert_eq!((end.x_m, end.y_m, end.v_m_s), (1.0, 1.0, 0.0));
        assert!((end.theta_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(pts[0].theta_rad, 0.0);
    }

    #[test]
    fn heading_is_continuous_across_the_branch_cut() {
        // Heading π−0.1 then −π+0.1: unwrapped it turns by +0.2.
        let a = std::f64::consts::PI - 0.1;
        let p = ReferencePath::from_waypoints(
            &[
                [0.0, 0.0],
                [a.cos(), a.sin()],
                [a.cos() - 1.0, a.sin() - 0.2],
            ],
            0.1,
            0.5,
        )
        .expect("path");
        for w in p.points().windows(2) {
            assert!((w[1].theta_rad - w[0].theta_rad).abs() < 0.5);
        }
        let mut out = Vec::new();
        p.window(0, 3, -3.0, &mut out);
        assert!((out[0].theta_rad - (a - TAU)).abs() < 1e-12);
    }

    #[test]
    fn projection_searches_forward_and_window_pads() {
        let p = ReferencePath::from_waypoints(&[[0.0, 0.0], [1.0, 0.0]], 0.1, 0.5).expect("path");
        assert_eq!(p.project(0.42, 0.3, 0, 30), 4);
        assert_eq!(p.project(0.0, 0.0, 4, 30), 4);
        assert_eq!(p.project(5.0, 0.0, 0, 3), 3);
        let mut out = Vec::new();
        p.window(9, 4, 0.0, &mut out);
        assert_eq!(out.len(), 4);
        assert_eq!(out[3], out[1]);
        assert_eq!(out[3].v_m_s, 0.0);
    }

    #[test]
    fn refuses_bad_waypoints() {
        assert_eq!(
            ReferencePath::from_waypoints(&[[1.0, 1.0], [1.0, 1.0]], 0.1, 0.5),
            Err(ReferenceError::TooFewWaypoints { distinct: 1 })
        );
        assert_eq!(
            ReferencePath::from_waypoints(&[[0.0, 0.0], [f64::NAN, 1.0]], 0.1, 0.5),
            Err(ReferenceError::NonFinite { index: 1 })
        );
    }
}
