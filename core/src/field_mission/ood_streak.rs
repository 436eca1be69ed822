//! A streak of out-of-distribution commands: the policy acting where its experts never went
//! (the thesis' bound is on the rate; a long streak is the policy lost, not noise).

/// Consecutive OOD commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OodStreak {
    streak: u32,
}

impl OodStreak {
    /// Forgets the streak.
    pub fn reset(&mut self) {
        self.streak = 0;
    }

    /// The current streak.
    pub fn streak(&self) -> u32 {
        self.streak
    }

    /// Adds a tick's verdict (`None`: no policy command this tick, or no support to judge
    /// it by, which neither extends nor ends the streak); true at `max` in a row (0: never).
    pub fn update(&mut self, ood: Option<bool>, max: u32) -> bool {
        match ood {
            Some(true) => self.streak += 1,
            Some(false) => self.streak = 0,
            None => {}
        }
        max > 0 && self.streak >= max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_unbroken_streak_trips() {
        let mut d = OodStreak::default();
        for _ in 0..4 {
            assert!(!d.update(Some(true), 5));
        }
        assert!(
            !d.update(None, 5),
            "a tick without a policy command keeps the streak"
        );
        assert!(d.update(Some(true), 5));
        assert!(!d.update(Some(false), 5));
        assert_eq!(d.streak(), 0);
        assert!(!(0..100).any(|_| d.update(Some(true), 0)), "0 disables it");
    }
}
