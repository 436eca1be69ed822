//! The filter itself: see the module docs for the rule it applies.
use super::settings::{SafetyInput, SafetySettings};
use super::status::{Limited, SafetyStatus, ZeroReason};
use crate::settings_error::SettingsError;
use crate::time::ns_from_s;
use serde::{Deserialize, Serialize};

/// A body-velocity command for a skid-steer robot (a `Twist`'s `linear.x` and `angular.z`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct VelocityCommand {
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub omega_rad_s: f64,
}

impl VelocityCommand {
    /// Standing still.
    pub const ZERO: Self = Self {
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    };

    /// A command of `v_m_s` and `omega_rad_s`.
    pub fn new(v_m_s: f64, omega_rad_s: f64) -> Self {
        Self { v_m_s, omega_rad_s }
    }

    /// True when both components are finite.
    pub fn is_finite(&self) -> bool {
        self.v_m_s.is_finite() && self.omega_rad_s.is_finite()
    }
}

/// Moves `prev` towards `target` by at most `max_step`; says whether it had to stop short.
fn rate_limit(prev: f64, target: f64, max_step: f64) -> (f64, bool) {
    if target > prev + max_step {
        (prev + max_step, true)
    } else if target < prev - max_step {
        (prev - max_step, true)
    } else {
        (target, false)
    }
}

/// Clamps `x` to `[-limit, limit]`; says whether it had to.
fn clamp_abs(x: f64, limit: f64) -> (f64, bool) {
    if x > limit {
        (limit, true)
    } else if x < -limit {
        (-limit, true)
    } else {
        (x, false)
    }
}

/// The safety filter's state: input stamps, the previous output, and the stop latch. Plain
/// data, so a run can be snapshotted (`Clone`, or serialized for a checkpoint) and replayed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyFilter {
    settings: SafetySettings,
    timeouts_ns: [u64; 3],
    required: [bool; 3],
    last_stamp_ns: [Option<u64>; 3],
    last_output: VelocityCommand,
    last_call_ns: Option<u64>,
    stopped: bool,
}

impl SafetyFilter {
    /// A filter for `settings`, refused with the bad field named if they do not validate.
    /// Starts at rest, with no input received.
    pub fn new(settings: SafetySettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut required = [false; 3];
        for i in &settings.required_inputs {
            required[i.index()] = true;
        }
        let timeouts_ns = SafetyInput::ALL.map(|i| ns_from_s(settings.timeout_s(i)));
        Ok(Self {
            settings,
            timeouts_ns,
            required,
            last_stamp_ns: [None; 3],
            last_output: VelocityCommand::ZERO,
            last_call_ns: None,
            stopped: false,
        })
    }

    /// The settings the filter runs with.
    pub fn settings(&self) -> &SafetySettings {
        &self.settings
    }

    /// Runs with `settings` from now on (an operator changing a limit while driving), keeping
    /// the last command and the inputs' times, so the rate limits ramp from where the robot
    /// is. Refused, and the old settings kept, when they do not validate.
    pub fn set_settings(&mut self, settings: SafetySettings) -> Result<(), SettingsError> {
        let next = Self::new(settings)?;
        self.settings = next.settings;
        self.timeouts_ns = next.timeouts_ns;
        self.required = next.required;
        Ok(())
    }

    /// Records that `input` arrived with stamp `stamp_ns` (its header stamp: the age that
    /// matters is the data's, not the delivery's). Keeps the newest stamp seen, so a late
    /// out-of-order message cannot make the input look older than it is.
    pub fn note_input(&mut self, input: SafetyInput, stamp_ns: u64) {
        let s = &mut self.last_stamp_ns[input.index()];
        *s = Some(s.map_or(stamp_ns, |old| old.max(stamp_ns)));
    }

    /// Sets the time `input` was last seen to exactly `stamp_ns` (a replay restores what the
    /// live node had; [`Self::note_input`] keeps the newest instead).
    pub fn restore_input(&mut self, input: SafetyInput, stamp_ns: u64) {
        self.last_stamp_ns[input.index()] = Some(stamp_ns);
    }

    /// `now_ns − last stamp` of `input`, ns (negative for a stamp in the future); `None`
    /// before the first one. For diagnostics.
    pub fn input_age_ns(&self, input: SafetyInput, now_ns: u64) -> Option<i128> {
        self.last_stamp_ns[input.index()].map(|s| i128::from(now_ns) - i128::from(s))
    }

    /// The last command output.
    pub fn last_output(&self) -> VelocityCommand {
        self.last_output
    }

    /// Filters `cmd`, asked at `now_ns`. The output is finite and within the limits whatever
    /// `cmd` and the inputs' stamps are.
    pub fn filter(&mut self, cmd: VelocityCommand, now_ns: u64) -> (VelocityCommand, SafetyStatus) {
        let previous = self.last_call_ns.replace(now_ns);
        if let Some(previous_ns) = previous.filter(|p| *p > now_ns) {
            return self.zero(ZeroReason::TimeWentBackwards {
                previous_ns,
                now_ns,
            });
        }
        if self.stopped {
            return self.zero(ZeroReason::Stopped);
        }
        if !cmd.is_finite() {
            return self.zero(ZeroReason::NonFiniteCommand);
        }
        if let Some(reason) = self.stale_input(now_ns) {
            return self.zero(reason);
        }

        let s = &self.settings;
        let mut limited = Limited::default();
        let (v, v_clamped) = clamp_abs(cmd.v_m_s, s.max_v_m_s);
        let (omega, omega_clamped) = clamp_abs(cmd.omega_rad_s, s.max_omega_rad_s);
        limited.v_clamped = v_clamped;
        limited.omega_clamped = omega_clamped;

        // The first call has no previous time: Δt = 0 holds the robot at rest for one cycle
        // rather than granting an arbitrary step.
        let dt_s = previous.map_or(0.0, |p| ((now_ns - p) as f64 * 1e-9).min(s.max_rate_dt_s));
        let prev = self.last_output;
        let (v, v_rate) = rate_limit(prev.v_m_s, v, s.max_accel_m_s2 * dt_s);
        let (omega, omega_rate) =
            rate_limit(prev.omega_rad_s, omega, s.max_angular_accel_rad_s2 * dt_s);
        limited.v_rate_limited = v_rate;
        limited.omega_rate_limited = omega_rate;

        let out = VelocityCommand::new(v, omega);
        self.last_output = out;
        (out, limited.into_status())
    }

    /// The zero command for shutdown (SIGINT/SIGTERM). Latches: every later
    /// [`Self::filter`] call also returns zero, until [`Self::resume`].
    pub fn stop(&mut self) -> VelocityCommand {
        self.stopped = true;
        self.last_output = VelocityCommand::ZERO;
        VelocityCommand::ZERO
    }

    /// Continues from `cmd`, sent at `sent_ns` by another filter (a hand-over between two
    /// command paths): the next [`Self::filter`] rate-limits from it, over the time since
    /// `sent_ns`. A non-finite `cmd` continues from rest.
    pub fn continue_from(&mut self, cmd: VelocityCommand, sent_ns: u64) {
        self.last_output = if cmd.is_finite() {
            cmd
        } else {
            VelocityCommand::ZERO
        };
        self.last_call_ns = Some(sent_ns);
    }

    /// Releases the [`Self::stop`] latch; the command ramps up from zero again.
    pub fn resume(&mut self) {
        self.stopped = false;
    }

    /// Forgets every input stamp and the previous output, as after construction (e.g. when
    /// a replay or simulation restarts its clock).
    pub fn reset(&mut self) {
        self.last_stamp_ns = [None; 3];
        self.last_output = VelocityCommand::ZERO;
        self.last_call_ns = None;
        self.stopped = false;
    }

    fn zero(&mut self, reason: ZeroReason) -> (VelocityCommand, SafetyStatus) {
        self.last_output = VelocityCommand::ZERO;
        (VelocityCommand::ZERO, SafetyStatus::Zeroed(reason))
    }

    /// The first required input that is missing or further than its timeout from `now_ns`
    /// (an age exactly equal to the timeout is still fresh).
    fn stale_input(&self, now_ns: u64) -> Option<ZeroReason> {
        for input in SafetyInput::ALL {
            let i = input.index();
            if !self.required[i] {
                continue;
            }
            let timeout_ns = self.timeouts_ns[i];
            match self.last_stamp_ns[i] {
                None => return Some(ZeroReason::NeverReceived(input)),
                Some(stamp) if stamp <= now_ns => {
                    let age_ns = now_ns - stamp;
                    if age_ns > timeout_ns {
                        return Some(ZeroReason::Stale { input, age_ns });
                    }
                }
                Some(stamp) => {
                    let ahead_ns = stamp - now_ns;
                    if ahead_ns > timeout_ns {
                        return Some(ZeroReason::FromTheFuture { input, ahead_ns });
                    }
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_hand_over_ramps_from_the_other_filters_command() {
        let s = SafetySettings {
            required_inputs: Vec::new(),
            ..SafetySettings::default()
        };
        let mut f = SafetyFilter::new(s.clone()).expect("valid");
        f.continue_from(VelocityCommand::new(0.6, 0.0), 1_000_000_000);
        // 0.1 s later a stop is asked: the ramp goes down from 0.6 by a·dt, not from rest.
        let (out, _) = f.filter(VelocityCommand::ZERO, 1_100_000_000);
        assert!(
            (out.v_m_s - (0.6 - s.max_accel_m_s2 * 0.1)).abs() < 1e-12,
            "{out:?}"
        );
        f.continue_from(VelocityCommand::new(f64::NAN, 0.0), 1_200_000_000);
        assert_eq!(f.last_output(), VelocityCommand::ZERO);
    }

    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;
    const T0: u64 = 1_700_000_000_000_000_000;

    /// A filter with every default input fresh at `T0`, and one call at `T0` at rest.
    fn fresh() -> SafetyFilter {
        let mut f = SafetyFilter::new(SafetySettings::default()).expect("defaults valid");
        feed(&mut f, T0);
        let (out, _) = f.filter(VelocityCommand::ZERO, T0);
        assert_eq!(out, VelocityCommand::ZERO);
        f
    }

    fn feed(f: &mut SafetyFilter, t_ns: u64) {
        f.note_input(SafetyInput::Cloud, t_ns);
        f.note_input(SafetyInput::Imu, t_ns);
    }

    #[test]
    fn in_limits_command_passes_after_ramping() {
        let mut f = fresh();
        // 0.5 m/s needs 0.5 / 1.5 = 0.333 s of ramp; ω 1.0 needs 0.125 s at 8 rad/s².
        let mut t = T0;
        let mut last = (VelocityCommand::ZERO, SafetyStatus::Passed);
        for _ in 0..5 {
            t += 100 * MS;
            feed(&mut f, t);
            last = f.filter(VelocityCommand::new(0.5, 1.0), t);
        }
        assert_eq!(last, (VelocityCommand::new(0.5, 1.0), SafetyStatus::Passed));
    }

    #[test]
    fn clamps_to_limits() {
        let mut f = fresh();
        let mut t = T0;
        let mut out = (VelocityCommand::ZERO, SafetyStatus::Passed);
        for _ in 0..20 {
            t += 100 * MS;
            feed(&mut f, t);
            out = f.filter(VelocityCommand::new(-5.0, 100.0), t);
        }
        assert_eq!(out.0, VelocityCommand::new(-1.2, 6.0));
        assert_eq!(
            out.1,
            SafetyStatus::Limited(Limited {
                v_clamped: true,
                omega_clamped: true,
                ..Limited::default()
            })
        );
    }

    #[test]
    fn rate_limits_follow_the_closed_form_ramp() {
        let mut f = fresh();
        // A step to (1.0, -3.9) at 20 Hz: v(t) = min(1.5 t, 1.0), ω(t) = -min(8 t, 3.9). Neither
        // limit is reached exactly on a sample, so the flags are unambiguous.
        for k in 1..=20u64 {
            let t = T0 + k * 50 * MS;
            feed(&mut f, t);
            let (out, status) = f.filter(VelocityCommand::new(1.0, -3.9), t);
            let ts = k as f64 * 0.05;
            assert!(
                (out.v_m_s - (1.5 * ts).min(1.0)).abs() < 1e-12,
                "k {k}: {out:?}"
            );
            assert!(
                (out.omega_rad_s + (8.0 * ts).min(3.9)).abs() < 1e-12,
                "k {k}: {out:?}"
            );
            let Limited {
                v_rate_limited,
                omega_rate_limited,
                ..
            } = match status {
                SafetyStatus::Limited(l) => l,
                _ => Limited::default(),
            };
            assert_eq!(v_rate_limited, 1.5 * ts < 1.0, "k {k}");
            assert_eq!(omega_rate_limited, 8.0 * ts < 3.9, "k {k}");
        }
        // And down again, just as fast.
        let t = T0 + 21 * 50 * MS;
        feed(&mut f, t);
        let (out, _) = f.filter(VelocityCommand::ZERO, t);
        assert!((out.v_m_s - (1.0 - 0.075)).abs() < 1e-12);
        assert!((out.omega_rad_s - (-3.9 + 0.4)).abs() < 1e-12);
    }

    #[test]
    fn a_long_pause_grants_only_max_rate_dt() {
        let mut f = fresh();
        // Inputs fresh but the filter not called for 0.28 s (< the cloud timeout, > max
        // 0.25 s): the step is 1.5 × 0.25, not 1.5 × 0.28.
        let t = T0 + 280 * MS;
        feed(&mut f, t);
        let (out, _) = f.filter(VelocityCommand::new(1.0, 0.0), t);
        assert!((out.v_m_s - 0.375).abs() < 1e-12, "{out:?}");
    }

    #[test]
    fn first_call_holds_at_rest() {
        let mut f = SafetyFilter::new(SafetySettings::default()).expect("valid");
        feed(&mut f, T0);
        let (out, status) = f.filter(VelocityCommand::new(1.0, 1.0), T0);
        assert_eq!(out, VelocityCommand::ZERO);
        assert!(matches!(status, SafetyStatus::Limited(_)));
    }

    #[test]
    fn stale_timeout_exactly_at_the_boundary() {
        // Cloud timeout 0.3 s: an age of exactly 300 000 000 ns is fresh, one ns more is not.
        let mut f = fresh();
        let mut t = T0;
        for _ in 0..10 {
            t += 50 * MS;
            f.note_input(SafetyInput::Imu, t);
            f.note_input(SafetyInput::Cloud, t);
            f.filter(VelocityCommand::new(0.3, 0.0), t);
        }
        let cloud_t = t;
        let at = cloud_t + 300 * MS;
        f.note_input(SafetyInput::Imu, at);
        let (out, status) = f.filter(VelocityCommand::new(0.3, 0.0), at);
        assert_eq!(status, SafetyStatus::Passed);
        assert_eq!(out.v_m_s, 0.3);

        let after = at + 1;
        f.note_input(SafetyInput::Imu, after);
        let (out, status) = f.filter(VelocityCommand::new(0.3, 0.0), after);
        assert_eq!(out, VelocityCommand::ZERO);
        assert_eq!(
            status,
            SafetyStatus::Zeroed(ZeroReason::Stale {
                input: SafetyInput::Cloud,
                age_ns: 300 * MS + 1
            })
        );
        assert!(status.to_string().contains("cloud is stale"), "{status}");

        // A fresh cloud again: ramps up from zero, not from 0.3.
        let t = after + 50 * MS;
        feed(&mut f, t);
        let (out, _) = f.filter(VelocityCommand::new(0.3, 0.0), t);
        assert!((out.v_m_s - 0.075).abs() < 1e-12, "{out:?}");
    }

    #[test]
    fn missing_and_future_inputs_zero() {
        let mut f = SafetyFilter::new(SafetySettings::default()).expect("valid");
        f.note_input(SafetyInput::Cloud, T0);
        let (out, status) = f.filter(VelocityCommand::new(0.3, 0.0), T0);
        assert_eq!(out, VelocityCommand::ZERO);
        assert_eq!(
            status,
            SafetyStatus::Zeroed(ZeroReason::NeverReceived(SafetyInput::Imu))
        );
        // Odometry is not required by default: its absence does not matter.
        f.note_input(SafetyInput::Imu, T0 + 100 * MS + 1);
        let (_, status) = f.filter(VelocityCommand::ZERO, T0);
        assert_eq!(
            status,
            SafetyStatus::Zeroed(ZeroReason::FromTheFuture {
                input: SafetyInput::Imu,
                ahead_ns: 100 * MS + 1
            })
        );
        let (_, status) = f.filter(VelocityCommand::ZERO, T0 + 1);
        assert_eq!(status, SafetyStatus::Passed);
    }

    #[test]
    fn non_finite_command_gives_zero() {
        for bad in [
            VelocityCommand::new(f64::NAN, 0.0),
            VelocityCommand::new(0.2, f64::INFINITY),
            VelocityCommand::new(f64::NEG_INFINITY, f64::NAN),
        ] {
            let mut f = fresh();
            let t = T0 + 100 * MS;
            feed(&mut f, t);
            f.filter(VelocityCommand::new(0.5, 0.5), t);
            let t = t + 100 * MS;
            feed(&mut f, t);
            let (out, status) = f.filter(bad, t);
            assert_eq!(out, VelocityCommand::ZERO);
            assert_eq!(status, SafetyStatus::Zeroed(ZeroReason::NonFiniteCommand));
            assert_eq!(f.last_output(), VelocityCommand::ZERO);
        }
    }

    #[test]
    fn time_going_backwards_gives_zero_then_recovers() {
        let mut f = fresh();
        let t = T0 + 100 * MS;
        feed(&mut f, t);
        f.filter(VelocityCommand::new(0.5, 0.0), t);
        let (out, status) = f.filter(VelocityCommand::new(0.5, 0.0), t - 1);
        assert_eq!(out, VelocityCommand::ZERO);
        assert_eq!(
            status,
            SafetyStatus::Zeroed(ZeroReason::TimeWentBackwards {
                previous_ns: t,
                now_ns: t - 1
            })
        );
        let (out, _) = f.filter(VelocityCommand::new(0.5, 0.0), t + 50 * MS - 1);
        assert!((out.v_m_s - 0.075).abs() < 1e-12, "{out:?}");
    }

    #[test]
    fn stop_latches_zero_until_resume() {
        let mut f = fresh();
        let t = T0 + 100 * MS;
        feed(&mut f, t);
        f.filter(VelocityCommand::new(0.5, 0.5), t);
        assert_eq!(f.stop(), VelocityCommand::ZERO);
        let (out, status) = f.filter(VelocityCommand::new(0.5, 0.5), t + MS);
        assert_eq!(out, VelocityCommand::ZERO);
        assert_eq!(status, SafetyStatus::Zeroed(ZeroReason::Stopped));
        f.resume();
        let (out, _) = f.filter(VelocityCommand::new(0.5, 0.0), t + 11 * MS);
        assert!((out.v_m_s - 0.015).abs() < 1e-12, "{out:?}");
    }

    #[derive(Debug, Clone)]
    struct Step {
        dt_ns: u64,
        backwards: bool,
        cloud_age_ns: Option<u64>,
        imu_age_ns: Option<u64>,
        v: f64,
        omega: f64,
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -20.0f64..20.0,
            1 => proptest::num::f64::ANY,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::MAX),
        ]
    }

    fn step() -> impl Strategy<Value = Step> {
        (
            0u64..600 * MS,
            proptest::bool::weighted(0.05),
            proptest::option::weighted(0.9, 0u64..400 * MS),
            proptest::option::weighted(0.9, 0u64..150 * MS),
            any_f64(),
            any_f64(),
        )
            .prop_map(
                |(dt_ns, backwards, cloud_age_ns, imu_age_ns, v, omega)| Step {
                    dt_ns,
                    backwards,
                    cloud_age_ns,
                    imu_age_ns,
                    v,
                    omega,
                },
            )
    }

    proptest! {
        #[test]
        fn output_is_always_finite_and_within_limits(steps in proptest::collection::vec(step(), 1..60)) {
            let s = SafetySettings::default();
            let mut f = SafetyFilter::new(s.clone()).expect("valid");
            let mut t = T0;
            let mut prev_t: Option<u64> = None;
            let mut prev = VelocityCommand::ZERO;
            for st in steps {
                t = if st.backwards { t - st.dt_ns } else { t + st.dt_ns };
                if let Some(a) = st.cloud_age_ns { f.note_input(SafetyInput::Cloud, t - a); }
                if let Some(a) = st.imu_age_ns { f.note_input(SafetyInput::Imu, t - a); }
                let (out, status) = f.filter(VelocityCommand::new(st.v, st.omega), t);
                prop_assert!(out.is_finite(), "{out:?}");
                prop_assert!(out.v_m_s.abs() <= s.max_v_m_s, "{out:?}");
                prop_assert!(out.omega_rad_s.abs() <= s.max_omega_rad_s, "{out:?}");
                if status.is_zeroed() {
                    prop_assert_eq!(out, VelocityCommand::ZERO);
                } else {
                    let dt_s = prev_t.map_or(0.0, |p| ((t - p) as f64 * 1e-9).min(s.max_rate_dt_s));
                    let tol = 1e-12;
                    prop_assert!((out.v_m_s - prev.v_m_s).abs() <= s.max_accel_m_s2 * dt_s + tol);
                    prop_assert!(
                        (out.omega_rad_s - prev.omega_rad_s).abs()
                            <= s.max_angular_accel_rad_s2 * dt_s + tol
                    );
                }
                prev = out;
                prev_t = Some(t);
            }
        }
    }
}
