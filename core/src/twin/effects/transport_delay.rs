//! Transport delay: the command reaches the motors some time after it was sent.
use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// Delays the target by `delay_s`: `u*(t) = u(t − d)`, linearly interpolated between the
/// targets of the steps around `t − d` (so the delay is continuous in `d`, as a least-squares
/// fit needs). Keeps the last ⌈d/dt⌉ + 1 targets; assumes a constant step. Before the line has
/// filled, the oldest target seen stands in for older ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransportDelay {
    /// Delay, s, in [0, 2]. Default 0.
    pub delay_s: f64,
    /// Targets of the latest steps, newest first (internal state: serialized with a twin's
    /// snapshot so a restored twin continues exactly; absent from params files).
    #[serde(skip_serializing_if = "VecDeque::is_empty")]
    history: VecDeque<TwinInput>,
}

impl Default for TransportDelay {
    fn default() -> Self {
        Self::new(0.0)
    }
}

impl TransportDelay {
    /// A delay of `delay_s` with an empty line.
    pub fn new(delay_s: f64) -> Self {
        Self {
            delay_s,
            history: VecDeque::new(),
        }
    }
}

impl TwinEffect for TransportDelay {
    fn command(&mut self, t: TwinInput, _state: &TwinState, dt_s: f64) -> TwinInput {
        if !(self.delay_s > 0.0 && dt_s > 0.0) {
            return t;
        }
        let steps = self.delay_s / dt_s;
        let n = steps.floor() as usize;
        let frac = steps - n as f64;
        self.history.push_front(t);
        self.history.truncate(n + 2);
        let at = |i: usize| {
            self.history
                .get(i)
                .or_else(|| self.history.back())
                .copied()
                .unwrap_or(t)
        };
        let (a, b) = (at(n), at(n + 1));
        TwinInput {
            v_m_s: a.v_m_s + frac * (b.v_m_s - a.v_m_s),
            omega_rad_s: a.omega_rad_s + frac * (b.omega_rad_s - a.omega_rad_s),
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if self.delay_s.is_finite() && (0.0..=2.0).contains(&self.delay_s) {
            Ok(())
        } else {
            Err(SettingsError::new(
                "delay_s",
                format!("must be in [0, 2], found {}", self.delay_s),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_arrives_after_the_delay() {
        let mut d = TransportDelay::new(0.05);
        let s = TwinState::default();
        let out: Vec<f64> = (0..6)
            .map(|i| {
                let u = if i >= 1 { 1.0 } else { 0.0 };
                d.command(TwinInput::new(u, 0.0), &s, 0.02).v_m_s
            })
            .collect();
        // Step sent at step 1; 0.05 s = 2.5 steps later it is half through.
        assert_eq!(&out[..3], &[0.0, 0.0, 0.0]);
        assert!((out[3] - 0.5).abs() < 1e-12, "{out:?}");
        assert_eq!(out[4], 1.0);
    }
}
