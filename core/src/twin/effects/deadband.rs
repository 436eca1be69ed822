//! Deadband: small commands do not move the robot (motor stiction, controller dead zone).
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{TwinEffect, TwinInput, TwinState};

/// A dead zone on each axis: `u* = sign(u)·max(|u| − d, 0)` (continuous, so the width can be
/// fitted by least squares).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Deadband {
    /// Half-width on v, m/s, in [0, 1]. Default 0.
    pub v_m_s: f64,
    /// Half-width on ω, rad/s, in [0, 2]. Default 0.
    pub omega_rad_s: f64,
}

impl Default for Deadband {
    fn default() -> Self {
        Self {
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        }
    }
}

fn dead_zone(u: f64, d: f64) -> f64 {
    u.signum() * (u.abs() - d).max(0.0)
}

impl TwinEffect for Deadband {
    fn command(&mut self, t: TwinInput, _state: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            v_m_s: dead_zone(t.v_m_s, self.v_m_s),
            omega_rad_s: dead_zone(t.omega_rad_s, self.omega_rad_s),
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        for (name, d, max) in [
            ("v_m_s", self.v_m_s, 1.0),
            ("omega_rad_s", self.omega_rad_s, 2.0),
        ] {
            if !(d.is_finite() && (0.0..=max).contains(&d)) {
                return Err(SettingsError::new(
                    name,
                    format!("must be in [0, {max}], found {d}"),
                ));
            }
        }
        Ok(())
    }
}
