//! Conversions between ROS `builtin_interfaces/Time` and the core's `u64` nanoseconds.
use phantom_msgs::Time;

/// Nanoseconds of a ROS time, `None` for times before the epoch (negative `sec`) or a
/// `nanosec` that is not below one second, which no well-formed stamp has.
pub fn ns_from_time(t: &Time) -> Option<u64> {
    let sec = u64::try_from(t.sec).ok()?;
    if t.nanosec >= 1_000_000_000 {
        return None;
    }
    Some(sec * 1_000_000_000 + u64::from(t.nanosec))
}

/// The ROS time of `t_ns`; saturates at `i32::MAX` seconds (year 2038) rather than wrapping.
pub fn time_from_ns(t_ns: u64) -> Time {
    let sec = t_ns / 1_000_000_000;
    match i32::try_from(sec) {
        Ok(sec) => Time {
            sec,
            nanosec: (t_ns % 1_000_000_000) as u32,
        },
        Err(_) => Time {
            sec: i32::MAX,
            nanosec: 999_999_999,
        },
    }
}

/// Seconds as whole nanoseconds, rounded to nearest, for durations from settings
/// (validated finite and positive, so the cast cannot misbehave).
pub(crate) fn ns_from_s(duration_s: f64) -> u64 {
    (duration_s * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let t = Time {
            sec: 1_700_000_000,
            nanosec: 123_456_789,
        };
        let ns = ns_from_time(&t);
        assert_eq!(ns, Some(1_700_000_000_123_456_789));
        assert_eq!(time_from_ns(1_700_000_000_123_456_789), t);
    }

    #[test]
    fn rejects_malformed() {
        assert_eq!(
            ns_from_time(&Time {
                sec: -1,
                nanosec: 0
            }),
            None
        );
        assert_eq!(
            ns_from_time(&Time {
                sec: 0,
                nanosec: 1_000_000_000
            }),
            None
        );
    }

    #[test]
    fn timeout_is_exact() {
        assert_eq!(ns_from_s(0.3), 300_000_000);
        assert_eq!(ns_from_s(0.1), 100_000_000);
    }
}
