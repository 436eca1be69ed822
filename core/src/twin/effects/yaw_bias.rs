//! Yaw bias: a constant pull to one side.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// Adds a constant offset to the yaw-rate target: `ω* = ω_cmd + bias`. Unequal left/right (or
/// front/rear) wheel speeds make a straight command curve; the thesis removed this by per-joint
/// motor tuning in its twin, the real robot may keep some.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct YawBias {
    /// Yaw-rate offset, rad/s, positive to the left. |bias| ≤ 1. Default 0.
    pub bias_rad_s: f64,
}

impl Default for YawBias {
    fn default() -> Self {
        Self { bias_rad_s: 0.0 }
    }
}

impl TwinEffect for YawBias {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            omega_rad_s: t.omega_rad_s + self.bias_rad_s,
            ..t
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if self.bias_rad_s.is_finite() && self.bias_rad_s.abs() <= 1.0 {
            Ok(())
        } else {
            Err(SettingsError::new(
                "bias_rad_s",
                format!("must be finite with |bias| <= 1, found {}", self.bias_rad_s),
            ))
        }
    }
}
