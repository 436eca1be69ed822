//! Speed-dependent slip: the faster the wheels turn, the larger the fraction lost to slip.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// The forward target loses a fraction growing with speed: `v* = v·(1 − k·|v|)` (applied to
/// the target, so the velocity state is the achieved body speed that odometry measures).
/// Meaningful for `k·|v| < 1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpeedSlip {
    /// Slip fraction per forward speed, s/m, in [−1, 1]. Default 0.
    pub k_s_m: f64,
}

impl Default for SpeedSlip {
    fn default() -> Self {
        Self { k_s_m: 0.0 }
    }
}

impl TwinEffect for SpeedSlip {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            v_m_s: t.v_m_s * (1.0 - self.k_s_m * t.v_m_s.abs()),
            ..t
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if self.k_s_m.is_finite() && self.k_s_m.abs() <= 1.0 {
            Ok(())
        } else {
            Err(SettingsError::new(
                "k_s_m",
                format!("must be in [-1, 1], found {}", self.k_s_m),
            ))
        }
    }
}
