//! A constant external force (a slope, a tow, wind on the canopy; domain randomization).
use serde::{Deserialize, Serialize};

use crate::settings_error::{finite, positive_finite, SettingsError};
use crate::twin::{BodyVelocity, Rate, TwinEffect, TwinInput, TwinState};

/// A constant world-frame force `F`. Its component along the heading accelerates the body,
/// `v̇ += F·(cos θ, sin θ)/m`; the skid-steer's tyres resist the lateral one, which only makes
/// the body creep sideways, `v_y += compliance · F·(−sin θ, cos θ)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExternalForce {
    /// World x component, N. Default 0.
    pub force_x_n: f64,
    /// World y component, N. Default 0.
    pub force_y_n: f64,
    /// Robot mass, kg. Default 14.5 (TerraSentia).
    pub mass_kg: f64,
    /// Lateral creep per newton of lateral force, m/s/N. Default 0.005.
    pub lateral_compliance_m_s_n: f64,
}

impl Default for ExternalForce {
    fn default() -> Self {
        Self {
            force_x_n: 0.0,
            force_y_n: 0.0,
            mass_kg: 14.5,
            lateral_compliance_m_s_n: 0.005,
        }
    }
}

impl TwinEffect for ExternalForce {
    #[inline]
    fn rate(&self, r: Rate, _t: &TwinInput, s: &TwinState) -> Rate {
        let (sin, cos) = s.theta_rad.sin_cos();
        Rate {
            dv_m_s2: r.dv_m_s2 + (self.force_x_n * cos + self.force_y_n * sin) / self.mass_kg,
            ..r
        }
    }

    #[inline]
    fn body(&self, b: BodyVelocity, s: &TwinState) -> BodyVelocity {
        let (sin, cos) = s.theta_rad.sin_cos();
        BodyVelocity {
            vy_m_s: b.vy_m_s
                + self.lateral_compliance_m_s_n * (-self.force_x_n * sin + self.force_y_n * cos),
            ..b
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        finite("force_x_n", self.force_x_n)?;
        finite("force_y_n", self.force_y_n)?;
        positive_finite("mass_kg", self.mass_kg)?;
        if !(self.lateral_compliance_m_s_n.is_finite() && self.lateral_compliance_m_s_n >= 0.0) {
            return Err(SettingsError::new(
                "lateral_compliance_m_s_n",
                format!(
                    "must be finite and >= 0, found {}",
                    self.lateral_compliance_m_s_n
                ),
            ));
        }
        Ok(())
    }
}
