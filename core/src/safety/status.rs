//! What the safety filter did to a command, and why.
use std::fmt;

use super::settings::SafetyInput;

/// The outcome of one filter call, for logs and `/phantom/...` diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafetyStatus {
    /// The command went through unchanged.
    Passed,
    /// The command was clamped and/or rate-limited.
    Limited(Limited),
    /// The output is zero, whatever was asked.
    Zeroed(ZeroReason),
}

impl SafetyStatus {
    /// True when the output was forced to zero.
    pub fn is_zeroed(&self) -> bool {
        matches!(self, Self::Zeroed(_))
    }
}

/// Which limits bound the command. At least one is true.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Limited {
    /// |v| was above `max_v_m_s`.
    pub v_clamped: bool,
    /// |ω| was above `max_omega_rad_s`.
    pub omega_clamped: bool,
    /// v changed faster than `max_accel_m_s2` allows.
    pub v_rate_limited: bool,
    /// ω changed faster than `max_angular_accel_rad_s2` allows.
    pub omega_rate_limited: bool,
}

impl Limited {
    fn any(&self) -> bool {
        self.v_clamped || self.omega_clamped || self.v_rate_limited || self.omega_rate_limited
    }

    pub(super) fn into_status(self) -> SafetyStatus {
        if self.any() {
            SafetyStatus::Limited(self)
        } else {
            SafetyStatus::Passed
        }
    }
}

/// Why the output was forced to zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZeroReason {
    /// A required input has not been received yet.
    NeverReceived(SafetyInput),
    /// A required input's last stamp is older than its timeout.
    Stale {
        /// The input.
        input: SafetyInput,
        /// now − stamp, ns.
        age_ns: u64,
    },
    /// A required input's last stamp is further in the future than its timeout: its clock
    /// and the filter's disagree, so its freshness is unknown.
    FromTheFuture {
        /// The input.
        input: SafetyInput,
        /// stamp − now, ns.
        ahead_ns: u64,
    },
    /// The command had a NaN or infinite component.
    NonFiniteCommand,
    /// `now_ns` was before the previous call's.
    TimeWentBackwards {
        /// The previous call's time, ns.
        previous_ns: u64,
        /// This call's time, ns.
        now_ns: u64,
    },
    /// [`super::SafetyFilter::stop`] was called (shutdown).
    Stopped,
}

impl fmt::Display for SafetyStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Passed => write!(f, "passed"),
            Self::Limited(l) => {
                write!(f, "limited:")?;
                for (on, what) in [
                    (l.v_clamped, " v clamped"),
                    (l.omega_clamped, " ω clamped"),
                    (l.v_rate_limited, " dv/dt limited"),
                    (l.omega_rate_limited, " dω/dt limited"),
                ] {
                    if on {
                        write!(f, "{what}")?;
                    }
                }
                Ok(())
            }
            Self::Zeroed(r) => write!(f, "zeroed: {r}"),
        }
    }
}

impl fmt::Display for ZeroReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NeverReceived(i) => write!(f, "no {} received yet", i.name()),
            Self::Stale { input, age_ns } => {
                write!(
                    f,
                    "{} is stale ({:.3} s old)",
                    input.name(),
                    *age_ns as f64 * 1e-9
                )
            }
            Self::FromTheFuture { input, ahead_ns } => write!(
                f,
                "{} stamp is {:.3} s in the future (clock mismatch)",
                input.name(),
                *ahead_ns as f64 * 1e-9
            ),
            Self::NonFiniteCommand => write!(f, "non-finite command"),
            Self::TimeWentBackwards {
                previous_ns,
                now_ns,
            } => write!(f, "time went backwards ({previous_ns} ns → {now_ns} ns)"),
            Self::Stopped => write!(f, "stopped"),
        }
    }
}
