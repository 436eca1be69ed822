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
//! it ticks. Recorded times are replayed ascending and once each (a recorder may log a message
//! twice); the replay engine keeps them as they are learned from the bag.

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
