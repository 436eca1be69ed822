//! Lateral slip: in a turn the body skids sideways, more the faster and tighter it turns.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{BodyVelocity, TwinEffect, TwinState};

/// Adds a sideways body velocity proportional to the centripetal demand: `v_y += k·v·ω`
/// (body stage: it moves the pose, the velocity states are unchanged). A skid-steer's centre
/// of rotation sits off the geometric centre, so `k` is that offset, in s (m per (m/s·rad/s)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LateralSlip {
    /// Lateral speed per v·ω, s, |k| ≤ 1, + = skids to the left. Default 0.
    pub k_s: f64,
}

impl Default for LateralSlip {
    fn default() -> Self {
        Self { k_s: 0.0 }
    }
}

impl TwinEffect for LateralSlip {
    #[inline]
    fn body(&self, b: BodyVelocity, s: &TwinState) -> BodyVelocity {
        BodyVelocity {
            vy_m_s: b.vy_m_s + self.k_s * s.v_m_s * s.omega_rad_s,
            ..b
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if self.k_s.is_finite() && self.k_s.abs() <= 1.0 {
            Ok(())
        } else {
            Err(SettingsError::new(
                "k_s",
                format!("must be in [-1, 1], found {}", self.k_s),
            ))
        }
    }
}
