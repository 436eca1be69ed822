//! Left/right asymmetry: one side's wheels run faster, so the robot curves in proportion to speed.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// Right wheels at `(1 + ε)` of the left ones' relative speed give, for a track width `B`, a
/// yaw-rate offset `ε·v/B`: `ω* = ω + k·v`, with `k = ε/B` the offset per unit forward speed.
/// (A [`YawBias`](super::YawBias) is the speed-independent pull.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LrAsymmetry {
    /// Yaw-rate offset per forward speed, rad/m (rad/s per m/s), + = curves left going forward;
    /// |k| ≤ 2. Default 0.
    pub omega_per_v_rad_m: f64,
}

impl Default for LrAsymmetry {
    fn default() -> Self {
        Self {
            omega_per_v_rad_m: 0.0,
        }
    }
}

impl TwinEffect for LrAsymmetry {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            omega_rad_s: t.omega_rad_s + self.omega_per_v_rad_m * t.v_m_s,
            ..t
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        let k = self.omega_per_v_rad_m;
        if k.is_finite() && k.abs() <= 2.0 {
            Ok(())
        } else {
            Err(SettingsError::new(
                "omega_per_v_rad_m",
                format!("must be finite with |k| <= 2, found {k}"),
            ))
        }
    }
}
