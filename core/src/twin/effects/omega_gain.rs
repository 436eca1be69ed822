//! Yaw-rate gain: a skid-steer turns slower than commanded.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// Scales the yaw-rate target: `ω* = gain · ω_cmd`. Skidding wheels move the instantaneous
/// centres of rotation outward, so the achieved yaw rate is roughly 1/1.1 to 1/1.9 of the
/// commanded one, depending on robot and terrain; the thesis found its twin turning too
/// readily against RTK trajectories and corrected exactly this.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OmegaGain {
    /// Achieved over commanded yaw rate, in (0, 2]. Default 0.7 (≈ 1/1.4, mid-range; sysid
    /// measures the robot's).
    pub gain: f64,
}

impl Default for OmegaGain {
    fn default() -> Self {
        Self { gain: 0.7 }
    }
}

impl TwinEffect for OmegaGain {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            omega_rad_s: self.gain * t.omega_rad_s,
            ..t
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if self.gain.is_finite() && self.gain > 0.0 && self.gain <= 2.0 {
            Ok(())
        } else {
            Err(SettingsError::new(
                "gain",
                format!("must be in (0, 2], found {}", self.gain),
            ))
        }
    }
}
