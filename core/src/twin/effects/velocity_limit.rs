//! Velocity limits: the platform's speed and yaw-rate envelope.
use serde::{Deserialize, Serialize};

use crate::settings_error::{finite, positive_finite, SettingsError};
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// Clamps the target (command stage) and the achieved velocities (post stage: disturbances
/// such as an external force cannot push the body past the envelope either).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VelocityLimit {
    /// Lowest forward speed (reverse), m/s. Default -1.2.
    pub v_min_m_s: f64,
    /// Highest forward speed, m/s. Default 1.2 (TerraSentia's MPC bound).
    pub v_max_m_s: f64,
    /// Largest |ω|, rad/s. Default 6 (TerraSentia's MPC bound).
    pub omega_max_rad_s: f64,
}

impl Default for VelocityLimit {
    fn default() -> Self {
        Self {
            v_min_m_s: -1.2,
            v_max_m_s: 1.2,
            omega_max_rad_s: 6.0,
        }
    }
}

impl TwinEffect for VelocityLimit {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            v_m_s: t.v_m_s.clamp(self.v_min_m_s, self.v_max_m_s),
            omega_rad_s: t
                .omega_rad_s
                .clamp(-self.omega_max_rad_s, self.omega_max_rad_s),
        }
    }

    fn post(&self, s: &mut TwinState) {
        s.v_m_s = s.v_m_s.clamp(self.v_min_m_s, self.v_max_m_s);
        s.omega_rad_s = s
            .omega_rad_s
            .clamp(-self.omega_max_rad_s, self.omega_max_rad_s);
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        finite("v_min_m_s", self.v_min_m_s)?;
        finite("v_max_m_s", self.v_max_m_s)?;
        if self.v_min_m_s > self.v_max_m_s {
            return Err(SettingsError::new(
                "v_max_m_s",
                format!(
                    "must be >= v_min_m_s ({}), found {}",
                    self.v_min_m_s, self.v_max_m_s
                ),
            ));
        }
        positive_finite("omega_max_rad_s", self.omega_max_rad_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamps_command_and_state() {
        let mut e = VelocityLimit::default();
        let s = TwinState::default();
        let t = e.command(TwinInput::new(3.0, -9.0), &s, 0.02);
        assert_eq!(t, TwinInput::new(1.2, -6.0));
        let t = e.command(TwinInput::new(-3.0, 0.5), &s, 0.02);
        assert_eq!(t, TwinInput::new(-1.2, 0.5));
        let mut s = TwinState {
            v_m_s: 2.0,
            omega_rad_s: 7.0,
            ..TwinState::default()
        };
        e.post(&mut s);
        assert_eq!((s.v_m_s, s.omega_rad_s), (1.2, 6.0));
    }
}
