//! Lost row: in a row, no stems on either side over a distance of odometry (driven out of
//! the row through a gap, or the row never found after a turn).
use super::stems::StemView;

/// Odometry driven since stems were last seen on either side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LostRowDetector {
    unseen_m: f64,
}

impl LostRowDetector {
    /// Forgets the distance (a new row).
    pub fn reset(&mut self) {
        self.unseen_m = 0.0;
    }

    /// Distance since the row was last seen, m.
    pub fn unseen_m(&self) -> f64 {
        self.unseen_m
    }

    /// Adds a tick that drove `driven_m` and saw `view`; true when no stems have been seen
    /// over `lost_row_m`.
    pub fn update(&mut self, view: &StemView, driven_m: f64, lost_row_m: f64) -> bool {
        if view.any_row() {
            self.unseen_m = 0.0;
        } else {
            self.unseen_m += driven_m.max(0.0);
        }
        self.unseen_m >= lost_row_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_unseen_over_the_distance_is_lost_and_seeing_one_side_resets_it() {
        let none = StemView::default();
        let one_side = StemView {
            right: true,
            ..StemView::default()
        };
        let mut d = LostRowDetector::default();
        assert!(!(0..14).any(|_| d.update(&none, 0.1, 1.5)));
        assert!(!d.update(&one_side, 0.1, 1.5));
        assert_eq!(d.unseen_m(), 0.0);
        let lost = (0..20).position(|_| d.update(&none, 0.1, 1.5));
        assert_eq!(
            lost,
            Some(14),
            "1.5 m at 0.1 m a tick (float sums: 15th tick)"
        );
    }
}
