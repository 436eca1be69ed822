//! When the replayed pipeline ticks.
//!
//! The live node ticks on its own clock every control period, starting one period after it
//! started; the bag does not record when it started, so a fixed grid cannot land on the live
//! tick times. Since the command depends on which cloud the tick saw and on input ages (the
//! stale guard), reproducing a live run needs the live tick times. They are in the bag when the
//! node's outputs were recorded:
//!
//! 1. `/phantom/status` carries `t_ns`, the exact `now_ns` the live node passed to `tick`: the
//!    replay ticks at those times, and equal inputs give equal commands.
//! 2. Else the recorded `/cmd_vel` log times (the recorder's receive time, a little after the
//!    tick): close to the live ticks, not exact (inputs that arrived in between are seen early).
//! 3. Else a fixed grid at the model's period from the first input message, as a node started
//!    with the recording would tick.
//!
//! At equal times, inputs come before the tick: the live node drains its subscriptions before
//! it ticks.

/// Where the tick times came from.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ScheduleSource {
    /// `t_ns` of the recorded status messages on `topic`.
    RecordedStatus {
        /// The status topic.
        topic: String,
    },
    /// Log times of the recorded commands on `topic`.
    RecordedCmdVel {
        /// The command topic.
        topic: String,
    },
    /// Every `period_ns` from the first input.
    FixedRate {
        /// Control period, ns.
        period_ns: u64,
    },
}

/// The tick times, ascending, and their origin.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TickSchedule {
    /// Tick times, ns, ascending, no duplicates.
    pub times_ns: Vec<u64>,
    /// Where they came from.
    pub source: ScheduleSource,
}

impl TickSchedule {
    /// Recorded tick times (any order, duplicates allowed: a recorder may see a message twice).
    pub fn recorded(mut times_ns: Vec<u64>, source: ScheduleSource) -> Self {
        times_ns.sort_unstable();
        times_ns.dedup();
        Self { times_ns, source }
    }

    /// Every `period_ns` from `first_input_ns + period_ns` up to `last_input_ns`.
    pub fn fixed(first_input_ns: u64, last_input_ns: u64, period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        let mut times_ns = Vec::new();
        let mut t = first_input_ns.saturating_add(period_ns);
        while t <= last_input_ns {
            times_ns.push(t);
            t = t.saturating_add(period_ns);
        }
        Self {
            times_ns,
            source: ScheduleSource::FixedRate { period_ns },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_grid_starts_one_period_after_the_first_input_and_stays_inside_the_bag() {
        let s = TickSchedule::fixed(1_000, 1_350, 100);
        assert_eq!(s.times_ns, vec![1_100, 1_200, 1_300]);
    }

    #[test]
    fn recorded_times_are_sorted_and_deduplicated() {
        let s = TickSchedule::recorded(
            vec![30, 10, 20, 20],
            ScheduleSource::RecordedCmdVel {
                topic: "/cmd_vel".into(),
            },
        );
        assert_eq!(s.times_ns, vec![10, 20, 30]);
    }
}
