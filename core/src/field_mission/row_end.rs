//! Row end: the grid's strips free of stems ahead of the farthest stem over `free_m`, after
//! `min_row_m` of odometry in the row, on `confirm_ticks` ticks in a row. Both halves are
//! needed: the grid alone mistakes a gap in both rows for the end, odometry alone does not know
//! the row's length.
use super::settings::RowEndSettings;
use super::stems::StemView;

/// Where the row ended, as seen at the tick that confirmed it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowEnd {
    /// The last stems' distance ahead of the robot, m (negative: already passed).
    pub last_stem_ahead_m: f64,
}

/// The row-end detector's count of consecutive free ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RowEndDetector {
    free_ticks: u32,
}

impl RowEndDetector {
    /// Forgets the count (a new row).
    pub fn reset(&mut self) {
        self.free_ticks = 0;
    }

    /// A tick with `view`, `row_m` of odometry into the row (`first_row_m`: the first row's
    /// length, once driven): the row end once confirmed.
    pub fn update(
        &mut self,
        view: &StemView,
        row_m: f64,
        first_row_m: Option<f64>,
        s: &RowEndSettings,
    ) -> Option<RowEnd> {
        let free = view.free_ahead_m().filter(|f| *f >= s.free_m);
        let min_m = s
            .min_row_m
            .max(first_row_m.map_or(0.0, |l| l * s.min_share_of_first_row));
        match (free, row_m >= min_m) {
            (Some(_), true) => self.free_ticks += 1,
            _ => self.free_ticks = 0,
        }
        (self.free_ticks >= s.confirm_ticks).then(|| RowEnd {
            last_stem_ahead_m: view.farthest_ahead_m.unwrap_or(0.0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::field_mission::stems::rows_reaching as reaching;

    impl RowEndDetector {
        fn update_test(&mut self, v: &StemView, row_m: f64, s: &RowEndSettings) -> Option<RowEnd> {
            self.update(v, row_m, None, s)
        }
    }

    #[test]
    fn after_the_first_row_the_end_needs_most_of_its_length() {
        let s = RowEndSettings::default();
        let mut d = RowEndDetector::default();
        // The first row was 30 m: at 15 m a free stretch is a gap in both rows, at 21 m an end.
        assert_eq!(d.update(&reaching(0.3), 15.0, Some(30.0), &s), None);
        assert_eq!(d.update(&reaching(0.3), 15.1, Some(30.0), &s), None);
        assert_eq!(d.update(&reaching(0.3), 21.0, Some(30.0), &s), None);
        assert!(d.update(&reaching(0.3), 21.1, Some(30.0), &s).is_some());
    }

    #[test]
    fn the_row_ends_when_the_cells_ahead_stay_free_after_the_minimum_distance() {
        let s = RowEndSettings::default();
        let mut d = RowEndDetector::default();
        // Stems to the grid's edge: no end.
        assert_eq!(d.update_test(&reaching(1.44), 5.0, &s), None);
        // Free over 1.25 m, but only 1 m into the row: not yet.
        assert_eq!(d.update_test(&reaching(0.25), 1.0, &s), None);
        assert_eq!(d.update_test(&reaching(0.25), 1.1, &s), None);
        // Past the minimum: confirmed on the second tick.
        assert_eq!(d.update_test(&reaching(0.25), 2.1, &s), None);
        let end = d.update_test(&reaching(0.2), 2.2, &s).expect("row end");
        assert!((end.last_stem_ahead_m - 0.2).abs() < 1e-12);
        // A one-tick gap is not confirmed; no stems at all is a lost row, not an end.
        let mut d = RowEndDetector::default();
        assert_eq!(d.update_test(&reaching(0.25), 5.0, &s), None);
        assert_eq!(d.update_test(&reaching(1.44), 5.1, &s), None);
        assert_eq!(d.update_test(&reaching(0.25), 5.2, &s), None);
        assert_eq!(d.update_test(&StemView::default(), 5.3, &s), None);
        assert_eq!(d.update_test(&StemView::default(), 5.4, &s), None);
    }
}
