//! First-order actuator lag: the body reaches a velocity step after tenths of a second.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{Rate, TwinEffect, TwinInput, TwinState};

/// Replaces the ideal actuator's rate by `v̇ = (v* − v)/τ_v`, `ω̇ = (ω* − ω)/τ_ω`, so a step
/// reaches 1 − e⁻¹ ≈ 63.2 % of its size after τ. A τ of 0 keeps the ideal actuator on that
/// axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FirstOrderLag {
    /// Time constant of v, s; 0 or ≥ dt_s/2 (RK4 on a lag is stable and monotone there).
    /// Default 0.25.
    pub tau_v_s: f64,
    /// Time constant of ω, s; 0 or ≥ dt_s/2. Default 0.2.
    pub tau_omega_s: f64,
}

impl Default for FirstOrderLag {
    fn default() -> Self {
        Self {
            tau_v_s: 0.25,
            tau_omega_s: 0.2,
        }
    }
}

impl TwinEffect for FirstOrderLag {
    #[inline]
    fn rate(&self, rate: Rate, t: &TwinInput, s: &TwinState) -> Rate {
        Rate {
            dv_m_s2: if self.tau_v_s > 0.0 {
                (t.v_m_s - s.v_m_s) / self.tau_v_s
            } else {
                rate.dv_m_s2
            },
            domega_rad_s2: if self.tau_omega_s > 0.0 {
                (t.omega_rad_s - s.omega_rad_s) / self.tau_omega_s
            } else {
                rate.domega_rad_s2
            },
        }
    }

    fn validate(&self, dt_s: f64) -> Result<(), SettingsError> {
        for (name, tau) in [("tau_v_s", self.tau_v_s), ("tau_omega_s", self.tau_omega_s)] {
            if !(tau.is_finite() && (tau == 0.0 || tau >= 0.5 * dt_s)) {
                return Err(SettingsError::new(
                    name,
                    format!("must be 0 or >= dt_s/2 ({}), found {tau}", 0.5 * dt_s),
                ));
            }
        }
        Ok(())
    }
}
