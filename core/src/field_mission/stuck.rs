//! Stuck: motion commanded over a whole window, and the odometry moved less than a few
//! centimetres (wheels spinning in mud, the body caught on a stem or a stone).
use std::collections::VecDeque;

use super::settings::StuckSettings;
use crate::route::Pose2;

/// The stuck detector's window of (time, position, commanded |v|).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StuckDetector {
    samples: VecDeque<(u64, [f64; 2], f64)>,
}

impl StuckDetector {
    /// Forgets the window (a new phase).
    pub fn reset(&mut self) {
        self.samples.clear();
    }

    /// Adds the tick at `t_ns` (pose, the command sent's |v|); true when stuck: the window is
    /// full, every command in it at least `min_cmd_v_m_s`, and no position in it farther than
    /// `min_motion_m` from the window's first.
    pub fn update(&mut self, t_ns: u64, pose: &Pose2, cmd_v_m_s: f64, s: &StuckSettings) -> bool {
        if cmd_v_m_s.abs() < s.min_cmd_v_m_s || !cmd_v_m_s.is_finite() {
            // Not commanded to move: nothing to judge.
            self.samples.clear();
            return false;
        }
        self.samples
            .push_back((t_ns, [pose.x_m, pose.y_m], cmd_v_m_s));
        let window_ns = (s.window_s * 1e9) as u64;
        // Keep one sample at or before the window's start, so "full" means the whole window.
        while self.samples.len() > 2 && t_ns.saturating_sub(self.samples[1].0) >= window_ns {
            self.samples.pop_front();
        }
        let Some(&(t0, p0, _)) = self.samples.front() else {
            return false;
        };
        if t_ns.saturating_sub(t0) < window_ns {
            return false;
        }
        self.samples
            .iter()
            .all(|(_, p, _)| (p[0] - p0[0]).hypot(p[1] - p0[1]) < s.min_motion_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn at(x: f64) -> Pose2 {
        Pose2 {
            x_m: x,
            y_m: 0.0,
            yaw_rad: 0.0,
        }
    }

    #[test]
    fn commanded_motion_without_odometry_motion_is_stuck_after_the_window() {
        let s = StuckSettings::default();
        let mut d = StuckDetector::default();
        // 10 Hz ticks at 0.3 m/s, the robot not moving: stuck once 3 s have passed.
        let first = (0..=40)
            .position(|k| d.update(k * S / 10, &at(0.0), 0.3, &s))
            .expect("stuck");
        assert_eq!(first, 30);
        // Moving as commanded: never stuck.
        let mut d = StuckDetector::default();
        assert!(!(0..100).any(|k| d.update(k * S / 10, &at(0.03 * k as f64), 0.3, &s)));
        // Standing still as commanded (v = 0), or with a pause in the commands: not stuck.
        let mut d = StuckDetector::default();
        assert!(!(0..100).any(|k| d.update(k * S / 10, &at(0.0), 0.0, &s)));
        let mut d = StuckDetector::default();
        assert!(!(0..100).any(|k| {
            let v = if k % 20 == 19 { 0.0 } else { 0.3 };
            d.update(k * S / 10, &at(0.0), v, &s)
        }));
    }
}
