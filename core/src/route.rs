//! A route of waypoints followed in order, each reached within a tolerance, and the waypoint
//! task's observation: the current waypoint in the robot frame.
//!
//! Shared by the `waypoint` node, the NMPC expert node and the simulator's waypoint task, so the
//! policy sees the same observation in training and on the robot. Poses are planar (x, y, yaw)
//! in the odometry frame.

/// A planar pose, m and rad.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// `p` (in the world frame) expressed in this pose's frame.
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let (dx, dy) = (p[0] - self.x_m, p[1] - self.y_m);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// `p` (in this pose's frame) expressed in the world frame.
    pub fn to_world(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [
            self.x_m + c * p[0] - s * p[1],
            self.y_m + s * p[0] + c * p[1],
        ]
    }
}

/// Where the robot is on its route.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum RouteState {
    /// No waypoints yet.
    Idle,
    /// Driving to waypoint `index`, `distance_m` away.
    Following {
        /// Index of the current waypoint.
        index: usize,
        /// Distance to it, m.
        distance_m: f64,
    },
    /// Every waypoint reached.
    Done,
}

/// What a route received while one is being followed did to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum RouteUpdate {
    /// The waypoints being followed, unchanged: the progress along them is kept. Planners and
    /// waypoint managers republish an unchanged route, often at 1–10 Hz; restarting it each
    /// time would send the robot back to waypoints it has passed.
    Unchanged,
    /// Other waypoints: followed from the first.
    Replaced,
}

/// Waypoints followed in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Route {
    waypoints: Vec<[f64; 2]>,
    next: usize,
    tolerance_m: f64,
}

impl Route {
    /// A route through `waypoints` (world frame, m), each reached within `tolerance_m`.
    pub fn new(waypoints: Vec<[f64; 2]>, tolerance_m: f64) -> Self {
        let waypoints = waypoints
            .into_iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .collect();
        Self {
            waypoints,
            next: 0,
            tolerance_m: tolerance_m.max(0.0),
        }
    }

    /// Follows `waypoints` within `tolerance_m` from now on ([`Route::new`]), unless they are
    /// the route already being followed, whose progress is then kept.
    pub fn replace(&mut self, waypoints: Vec<[f64; 2]>, tolerance_m: f64) -> RouteUpdate {
        let new = Self::new(waypoints, tolerance_m);
        if new.waypoints == self.waypoints && new.tolerance_m == self.tolerance_m {
            RouteUpdate::Unchanged
        } else {
            *self = new;
            RouteUpdate::Replaced
        }
    }

    /// The waypoints.
    pub fn waypoints(&self) -> &[[f64; 2]] {
        &self.waypoints
    }

    /// Index of the current waypoint (== len when done).
    pub fn next_index(&self) -> usize {
        self.next
    }

    /// Advances past every waypoint within tolerance of `pose` and reports the state.
    pub fn update(&mut self, pose: &Pose2) -> RouteState {
        if self.waypoints.is_empty() {
            return RouteState::Idle;
        }
        while let Some(w) = self.waypoints.get(self.next) {
            let d = (w[0] - pose.x_m).hypot(w[1] - pose.y_m);
            if d > self.tolerance_m {
                return RouteState::Following {
                    index: self.next,
                    distance_m: d,
                };
            }
            self.next += 1;
        }
        RouteState::Done
    }

    /// The current waypoint in the robot frame (x forward, y left, m); `None` when idle or done.
    pub fn observation(&self, pose: &Pose2) -> Option<[f32; 2]> {
        let w = self.waypoints.get(self.next)?;
        let l = pose.to_local(*w);
        Some([l[0] as f32, l[1] as f32])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_republished_route_keeps_its_progress_and_a_new_one_starts_over() {
        let wps = vec![[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        let mut route = Route::new(wps.clone(), 0.2);
        let at = |x_m| Pose2 {
            x_m,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        route.update(&at(1.05));
        assert_eq!(route.next_index(), 1);
        assert_eq!(route.replace(wps.clone(), 0.2), RouteUpdate::Unchanged);
        assert_eq!(route.next_index(), 1, "the same route, republished");
        // Non-finite points are dropped before the comparison, as `new` drops them.
        let with_nan = vec![[1.0, 0.0], [f64::NAN, 0.0], [2.0, 0.0], [3.0, 0.0]];
        assert_eq!(route.replace(with_nan, 0.2), RouteUpdate::Unchanged);
        assert_eq!(route.replace(wps.clone(), 0.3), RouteUpdate::Replaced);
        assert_eq!(route.next_index(), 0, "another tolerance is another route");
        route.update(&at(1.05));
        let moved = vec![[1.0, 0.0], [2.0, 0.5], [3.0, 0.0]];
        assert_eq!(route.replace(moved.clone(), 0.3), RouteUpdate::Replaced);
        assert_eq!((route.next_index(), route.waypoints()), (0, &moved[..]));
    }

    #[test]
    fn local_and_world_are_inverse_and_match_closed_form() {
        let pose = Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        // A point 1 m ahead of a robot facing +y is at (1, 3).
        let w = pose.to_world([1.0, 0.0]);
        assert!((w[0] - 1.0).abs() < 1e-12 && (w[1] - 3.0).abs() < 1e-12);
        let l = pose.to_local([0.0, 2.0]);
        assert!(
            (l[0] - 0.0).abs() < 1e-12 && (l[1] - 1.0).abs() < 1e-12,
            "{l:?}"
        );
    }

    #[test]
    fn waypoints_are_reached_in_order_within_tolerance() {
        let mut r = Route::new(vec![[1.0, 0.0], [2.0, 0.0], [f64::NAN, 0.0]], 0.2);
        assert_eq!(r.waypoints().len(), 2, "non-finite waypoints are dropped");
        let at = |x| Pose2 {
            x_m: x,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        assert_eq!(
            r.update(&at(0.0)),
            RouteState::Following {
                index: 0,
                distance_m: 1.0
            }
        );
        assert_eq!(r.observation(&at(0.0)), Some([1.0, 0.0]));
        // Exactly at the tolerance counts as reached; one hop skips both if both are within it.
        assert!(matches!(
            r.update(&at(0.8)),
            RouteState::Following { index: 1, .. }
        ));
        assert_eq!(r.update(&at(1.9)), RouteState::Done);
        assert_eq!(r.observation(&at(1.9)), None);
        assert_eq!(Route::default().update(&at(0.0)), RouteState::Idle);
    }
}
