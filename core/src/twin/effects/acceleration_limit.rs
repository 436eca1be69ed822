//! Acceleration limits: the motors' torque bounds.
use serde::{Deserialize, Serialize};

use crate::settings_error::{positive_finite, SettingsError};
use crate::twin::{Rate, TwinEffect, TwinInput, TwinState};

/// Clamps the velocity rate reaching it (list it after the lag): `|v̇| ≤ a_max`,
/// `|ω̇| ≤ α_max`. On the ideal actuator it acts as a rate limiter on the command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AccelerationLimit {
    /// Largest |dv/dt|, m/s². Default 2.0.
    pub a_max_m_s2: f64,
    /// Largest |dω/dt|, rad/s². Default 10.0.
    pub alpha_max_rad_s2: f64,
}

impl Default for AccelerationLimit {
    fn default() -> Self {
        Self {
            a_max_m_s2: 2.0,
            alpha_max_rad_s2: 10.0,
        }
    }
}

impl TwinEffect for AccelerationLimit {
    #[inline]
    fn rate(&self, r: Rate, _t: &TwinInput, _s: &TwinState) -> Rate {
        Rate {
            dv_m_s2: r.dv_m_s2.clamp(-self.a_max_m_s2, self.a_max_m_s2),
            domega_rad_s2: r
                .domega_rad_s2
                .clamp(-self.alpha_max_rad_s2, self.alpha_max_rad_s2),
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        positive_finite("a_max_m_s2", self.a_max_m_s2)?;
        positive_finite("alpha_max_rad_s2", self.alpha_max_rad_s2)
    }
}
