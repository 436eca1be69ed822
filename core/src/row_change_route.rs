//! The row change's route: the nominal maneuver as waypoints, fixed in the odometry frame when
//! the maneuver starts, and the row-change observation's `waypoint[2]`: the next of them in
//! the robot frame.
//!
//! Why the policy needs it: the occupancy grid alone does not say where in the headland the robot
//! is once the rows are behind it. Memoryless grid policies spawned along the maneuver learned its
//! end but never the turn (measured: `docs/experiments.md`, "Row change, diagnosed"); with only the
//! goal point added they steered at it, across the row end, or circled away. The row-change expert
//! itself dead-reckons from its start pose. So the route is what the expert would drive — out past
//! the row end, a half circle of radius `row_spacing_m / 2` over the headland, into the neighbour
//! row on the left — and the policy, from the grid, drives it around the actual row ends. Training
//! and the `row_change` node build it the same way: the odometry pose at the maneuver's start, then
//! each pose advances it. Odometry drift, a start off the centre line or early/late, and a wrong
//! `row_spacing_m` are training noise.
//!
//! A right row change ([`RowChangeRouteSettings::direction`] `right`) is the left one's mirror
//! image: every waypoint's lateral offset from the start negated. A policy trained on left
//! ones drives it through the mirrored command path (`phantom_policy::mirror`).
pub use crate::expert::TurnDirection;
use crate::route::Pose2;
use crate::SettingsError;

/// How the route is placed relative to the start pose.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RowChangeRouteSettings {
    /// Distance between row centre lines, m (to the neighbour row the maneuver enters).
    pub row_spacing_m: f64,
    /// Which side the neighbour row lies on (`left` | `right`). Default left.
    pub direction: TurnDirection,
    /// Distance from the start pose to the row end, along the start heading, m (the task
    /// starts 1 m before it).
    pub row_end_ahead_m: f64,
    /// The half circle starts this far past the row end, m.
    pub exit_past_end_m: f64,
    /// The last waypoint (the goal) lies this far inside the neighbour row, m.
    pub goal_inside_m: f64,
    /// A waypoint is reached within this distance, m.
    pub tolerance_m: f64,
}

impl Default for RowChangeRouteSettings {
    fn default() -> Self {
        Self {
            row_spacing_m: 0.76,
            direction: TurnDirection::Left,
            row_end_ahead_m: 1.0,
            exit_past_end_m: 0.5,
            goal_inside_m: 1.0,
            tolerance_m: 0.25,
        }
    }
}

impl RowChangeRouteSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let within = |field: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(SettingsError::new(
                    field,
                    format!("{v} is not within {lo}–{hi} m"),
                ))
            }
        };
        within("row_spacing_m", self.row_spacing_m, 0.2, 3.0)?;
        within("row_end_ahead_m", self.row_end_ahead_m, -2.0, 10.0)?;
        within("exit_past_end_m", self.exit_past_end_m, 0.0, 5.0)?;
        within("goal_inside_m", self.goal_inside_m, 0.0, 10.0)?;
        within("tolerance_m", self.tolerance_m, 0.01, 2.0)
    }
}

/// Waypoints on the half circle (the two ends included).
const ARC_WAYPOINTS: usize = 5;

/// One maneuver's waypoints in the odometry frame and the next one to reach.
#[derive(Debug, Clone, PartialEq)]
pub struct RowChangeRoute {
    start: [f64; 2],
    waypoints: Vec<[f64; 2]>,
    next: usize,
    tolerance_m: f64,
}

impl RowChangeRoute {
    /// The route of a maneuver started at `start` (odometry frame): the exit point, the half
    /// circle at 45° steps, the neighbour row's mouth, and the goal inside that row (on the
    /// settings' side).
    pub fn from_start(start: &Pose2, settings: &RowChangeRouteSettings) -> Self {
        let s = settings;
        let r = 0.5 * s.row_spacing_m;
        let exit = s.row_end_ahead_m + s.exit_past_end_m;
        let mut local: Vec<[f64; 2]> = (0..ARC_WAYPOINTS)
            .map(|i| {
                let phi = std::f64::consts::PI * i as f64 / (ARC_WAYPOINTS - 1) as f64;
                [exit + r * phi.sin(), r - r * phi.cos()]
            })
            .collect();
        // The neighbour row's mouth, so the robot lines up with the row before it enters.
        local.push([s.row_end_ahead_m, s.row_spacing_m]);
        local.push([s.row_end_ahead_m - s.goal_inside_m, s.row_spacing_m]);
        if s.direction == TurnDirection::Right {
            local.iter_mut().for_each(|p| p[1] = -p[1]);
        }
        Self {
            start: [start.x_m, start.y_m],
            waypoints: local.into_iter().map(|p| start.to_world(p)).collect(),
            next: 0,
            tolerance_m: s.tolerance_m,
        }
    }

    /// The waypoints, odometry frame, m.
    pub fn waypoints(&self) -> &[[f64; 2]] {
        &self.waypoints
    }

    /// Index of the next waypoint (the last one stays next once reached: it is the goal).
    pub fn next_index(&self) -> usize {
        self.next
    }

    /// Advances past each waypoint that `pose` is within tolerance of, or has passed (it
    /// lies behind the robot, within twice the spacing of the half circle's waypoints), so a
    /// waypoint missed by a few centimetres does not send the robot back for it. The goal is
    /// never passed.
    pub fn update(&mut self, pose: &Pose2) {
        let last = self.waypoints.len() - 1;
        while self.next < last {
            let w = self.waypoints[self.next];
            let l = pose.to_local(w);
            let d = l[0].hypot(l[1]);
            if d <= self.tolerance_m || (l[0] < 0.0 && d <= 1.0) {
                self.next += 1;
            } else {
                break;
            }
        }
    }

    /// Distance from `p` (odometry frame) to the route's polyline, from the start through
    /// every waypoint, m: how far the robot has strayed from the maneuver.
    pub fn distance_m(&self, p: [f64; 2]) -> f64 {
        std::iter::once(&self.start)
            .chain(&self.waypoints)
            .zip(&self.waypoints)
            .map(|(a, b)| {
                let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
                let len2 = ab[0] * ab[0] + ab[1] * ab[1];
                let t = if len2 > 0.0 {
                    ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Where `p` (odometry frame) lies across the next row, once among its stems: its offset
    /// from the row's centre line (the line from the row's mouth to the goal), m, positive to
    /// the left looking down the row; `None` until `p` is `past_m` beyond the mouth toward
    /// the goal (still in the headland), or when the goal is at the mouth.
    pub fn next_row_offset_m(&self, p: [f64; 2], past_m: f64) -> Option<f64> {
        let n = self.waypoints.len();
        let (mouth, goal) = (self.waypoints[n - 2], self.waypoints[n - 1]);
        let d = [goal[0] - mouth[0], goal[1] - mouth[1]];
        let len = d[0].hypot(d[1]);
        if len <= 1e-9 {
            return None;
        }
        let u = [d[0] / len, d[1] / len];
        let ap = [p[0] - mouth[0], p[1] - mouth[1]];
        let along = ap[0] * u[0] + ap[1] * u[1];
        (along >= past_m).then(|| u[0] * ap[1] - u[1] * ap[0])
    }

    /// The next waypoint in the frame of `pose` (x forward, y left, m): the observation's
    /// `waypoint[2]`.
    pub fn observation(&self, pose: &Pose2) -> [f32; 2] {
        let l = pose.to_local(self.waypoints[self.next]);
        [l[0] as f32, l[1] as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9
    }

    #[test]
    fn the_route_goes_out_around_and_into_the_row_on_the_left() {
        let start = Pose2 {
            x_m: 2.0,
            y_m: -1.0,
            yaw_rad: FRAC_PI_2,
        };
        let route = RowChangeRoute::from_start(&start, &RowChangeRouteSettings::default());
        let w = route.waypoints();
        assert_eq!(w.len(), ARC_WAYPOINTS + 2);
        // Facing +y: the exit 1.5 m ahead; the half circle's far side 0.38 m further and 0.38
        // m to the left (−x); its end one row spacing to the left; the neighbour's mouth at
        // the row end; the goal back level with the start.
        assert!(close(w[0], [2.0, 0.5]), "{:?}", w[0]);
        assert!(close(w[2], [1.62, 0.88]), "{:?}", w[2]);
        assert!(close(w[4], [1.24, 0.5]), "{:?}", w[4]);
        assert!(close(w[5], [1.24, 0.0]), "{:?}", w[5]);
        assert!(close(w[6], [1.24, -1.0]), "{:?}", w[6]);
        let o = route.observation(&start);
        assert!((o[0] - 1.5).abs() < 1e-6 && o[1].abs() < 1e-6, "{o:?}");
        // The next row runs from the mouth (1.24, 0) toward −y: in the headland no offset;
        // 0.5 m inside, one row spacing further to −x (the row beyond) is 0.76 m to the
        // right looking down the row (−y), i.e. an offset of −0.76.
        assert_eq!(route.next_row_offset_m([1.24, 0.5], 0.3), None);
        assert_eq!(route.next_row_offset_m([1.24, -0.2], 0.3), None);
        let o = route.next_row_offset_m([1.24, -0.5], 0.3).expect("inside");
        assert!(o.abs() < 1e-9, "{o}");
        let o = route.next_row_offset_m([0.48, -0.5], 0.3).expect("inside");
        assert!((o + 0.76).abs() < 1e-9, "{o}");
    }

    #[test]
    fn waypoints_are_reached_in_order_passed_ones_skipped_and_the_goal_stays() {
        let start = Pose2::default();
        let mut route = RowChangeRoute::from_start(&start, &RowChangeRouteSettings::default());
        // Far from everything: nothing is reached.
        route.update(&Pose2 {
            x_m: 0.5,
            y_m: 0.0,
            yaw_rad: 0.0,
        });
        assert_eq!(route.next_index(), 0);
        // At the exit point: the first waypoint is reached.
        route.update(&Pose2 {
            x_m: 1.45,
            y_m: 0.05,
            yaw_rad: 0.0,
        });
        assert_eq!(route.next_index(), 1);
        // At the far side of the half circle, facing +y: 45° was passed (behind, 0.32 m
        // away), 90° is reached, 135° is 0.28 m ahead.
        route.update(&Pose2 {
            x_m: 1.90,
            y_m: 0.40,
            yaw_rad: FRAC_PI_2,
        });
        assert_eq!(route.next_index(), 3);
        // Out of the half circle, then at the goal and beyond it: the goal stays the next
        // waypoint.
        for x in [1.6, 1.0, 0.0, -1.0] {
            route.update(&Pose2 {
                x_m: x,
                y_m: 0.76,
                yaw_rad: PI,
            });
        }
        assert_eq!(route.next_index(), 6);
        let o = route.observation(&Pose2 {
            x_m: -1.0,
            y_m: 0.76,
            yaw_rad: PI,
        });
        assert!((o[0] + 1.0).abs() < 1e-6 && o[1].abs() < 1e-6, "{o:?}");
    }

    #[test]
    fn the_distance_to_the_route_is_to_its_polyline_from_the_start() {
        let route =
            RowChangeRoute::from_start(&Pose2::default(), &RowChangeRouteSettings::default());
        // On the exit leg, beside it, and far out in the headland.
        assert!(route.distance_m([0.7, 0.0]) < 1e-9);
        assert!((route.distance_m([0.7, -0.3]) - 0.3).abs() < 1e-9);
        assert!((route.distance_m([1.5, -2.0]) - 2.0).abs() < 1e-9);
        // The goal leg, inside the neighbour row.
        assert!((route.distance_m([0.5, 0.86]) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_right_route_is_the_left_ones_mirror_image() {
        let start = Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: 0.3,
        };
        let left = RowChangeRoute::from_start(&start, &RowChangeRouteSettings::default());
        let right = RowChangeRoute::from_start(
            &start,
            &RowChangeRouteSettings {
                direction: TurnDirection::Right,
                ..Default::default()
            },
        );
        for (l, r) in left.waypoints().iter().zip(right.waypoints()) {
            let (l, r) = (start.to_local(*l), start.to_local(*r));
            assert!((l[0] - r[0]).abs() < 1e-9 && (l[1] + r[1]).abs() < 1e-9);
        }
        // The goal 0.76 m to the right of the start.
        let g = start.to_local(*right.waypoints().last().expect("goal"));
        assert!((g[1] + 0.76).abs() < 1e-9, "{g:?}");
    }

    #[test]
    fn bad_settings_name_the_field() {
        let bad = RowChangeRouteSettings {
            row_spacing_m: f64::NAN,
            ..Default::default()
        };
        assert_eq!(bad.validate().expect_err("refused").field, "row_spacing_m");
        let bad = RowChangeRouteSettings {
            tolerance_m: 0.0,
            ..Default::default()
        };
        assert_eq!(bad.validate().expect_err("refused").field, "tolerance_m");
        RowChangeRouteSettings::default()
            .validate()
            .expect("defaults are valid");
    }
}
