//! Wheel slip: on low-friction ground the wheels turn faster than the body moves.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{BodyVelocity, TwinEffect, TwinState};

/// Scales the body velocity that moves the pose, `v_x = η_v·v`, `ω_b = η_ω·ω`, while the
/// velocity states (what the wheels do) are unchanged. Domain randomization draws η from the
/// wheel friction; 1 is no slip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WheelSlip {
    /// Forward efficiency η_v in (0, 1.5]. Default 1.
    pub v_efficiency: f64,
    /// Yaw efficiency η_ω in (0, 1.5]. Default 1.
    pub omega_efficiency: f64,
}

impl Default for WheelSlip {
    fn default() -> Self {
        Self {
            v_efficiency: 1.0,
            omega_efficiency: 1.0,
        }
    }
}

impl TwinEffect for WheelSlip {
    #[inline]
    fn body(&self, b: BodyVelocity, _s: &TwinState) -> BodyVelocity {
        BodyVelocity {
            vx_m_s: self.v_efficiency * b.vx_m_s,
            vy_m_s: self.v_efficiency * b.vy_m_s,
            omega_rad_s: self.omega_efficiency * b.omega_rad_s,
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        for (name, eta) in [
            ("v_efficiency", self.v_efficiency),
            ("omega_efficiency", self.omega_efficiency),
        ] {
            if !(eta.is_finite() && eta > 0.0 && eta <= 1.5) {
                return Err(SettingsError::new(
                    name,
                    format!("must be in (0, 1.5], found {eta}"),
                ));
            }
        }
        Ok(())
    }
}
