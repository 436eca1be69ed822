//! Repeated proximity to stems: too many ticks, within a time window, with a stem within the
//! margin of the body. One brush past a leaning stem is normal; a robot that keeps scraping
//! the row is drifting into it.
use std::collections::VecDeque;

use super::settings::ProximitySettings;

/// The times of the recent ticks with a stem too close.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ProximityDetector {
    close_ns: VecDeque<u64>,
}

impl ProximityDetector {
    /// Forgets the window.
    pub fn reset(&mut self) {
        self.close_ns.clear();
    }

    /// Ticks with a stem too close within the window ending at the latest.
    pub fn count(&self) -> usize {
        self.close_ns.len()
    }

    /// Adds the tick at `t_ns` (whether a stem was too close); true when the window holds
    /// `max_ticks` of them.
    pub fn update(&mut self, t_ns: u64, too_close: bool, s: &ProximitySettings) -> bool {
        if too_close {
            self.close_ns.push_back(t_ns);
        }
        let window_ns = (s.window_s * 1e9) as u64;
        while self
            .close_ns
            .front()
            .is_some_and(|t| t_ns.saturating_sub(*t) > window_ns)
        {
            self.close_ns.pop_front();
        }
        self.close_ns.len() >= s.max_ticks as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_proximity_within_the_window_trips_and_sparse_contacts_do_not() {
        let s = ProximitySettings {
            max_ticks: 3,
            window_s: 2.0,
        };
        let ms = 1_000_000;
        let mut d = ProximityDetector::default();
        assert!(!d.update(0, true, &s));
        assert!(!d.update(500 * ms, true, &s));
        assert!(!d.update(900 * ms, false, &s));
        assert!(d.update(1_500 * ms, true, &s));
        // One contact every 1.5 s: never three within 2 s.
        let mut d = ProximityDetector::default();
        assert!(!(0..50).any(|k| d.update(k * 1_500 * ms, true, &s)));
        assert_eq!(d.count(), 2);
    }
}
