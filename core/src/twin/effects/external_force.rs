//! A constant external force (a slope, a tow, wind on the canopy; domain randomization).
use serde::{Deserialize, Serialize};

use crate::settings_error::{finite, nonnegative_finite, positive_finite, SettingsError};
use crate::twin::{BodyVelocity, Rate, TwinEffect, TwinInput, TwinState};

/// A constant world-frame force `F`. Its component along the heading accelerates the body,
/// `v̇ += F·(cos θ, sin θ)/m`; the skid-steer's tyres resist the lateral one, which only makes
/// the body creep sideways, `v_y += c_lat (1 + k |ω|) F·(−sin θ, cos θ)`.
///
/// A robot whose wheels are velocity-servoed feels the force along its heading mostly as a
/// yield of the servo and of the tyres, not as an acceleration: the odometry's forward speed
/// creeps by `c_long (1 + k |ω|) F·(cos θ, sin θ)` (body stage, as a wheel slip moves the pose).
/// In a skid turn every wheel already slides sideways, so friction no longer holds the body
/// and both creeps grow with the yaw rate (`k`; the MuJoCo skid-steer on a 5° slope: 0.011 m/s
/// of forward creep driving straight, 0.046 m/s turning at 0.37 rad/s). `c_long` and `k`
/// default to 0, the force model as it was.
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
    /// Forward creep per newton of force along the heading, m/s/N. Default 0.
    pub longitudinal_compliance_m_s_n: f64,
    /// Growth of both creeps per rad/s of yaw rate, s/rad (`k`). Default 0.
    pub turn_creep_s_rad: f64,
}

impl Default for ExternalForce {
    fn default() -> Self {
        Self {
            force_x_n: 0.0,
            force_y_n: 0.0,
            mass_kg: 14.5,
            lateral_compliance_m_s_n: 0.005,
            longitudinal_compliance_m_s_n: 0.0,
            turn_creep_s_rad: 0.0,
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
        let turn = 1.0 + self.turn_creep_s_rad * s.omega_rad_s.abs();
        let along = self.force_x_n * cos + self.force_y_n * sin;
        let across = -self.force_x_n * sin + self.force_y_n * cos;
        BodyVelocity {
            vx_m_s: b.vx_m_s + self.longitudinal_compliance_m_s_n * turn * along,
            vy_m_s: b.vy_m_s + self.lateral_compliance_m_s_n * turn * across,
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
        nonnegative_finite(
            "longitudinal_compliance_m_s_n",
            self.longitudinal_compliance_m_s_n,
        )?;
        nonnegative_finite("turn_creep_s_rad", self.turn_creep_s_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn creep_follows_the_force_and_grows_in_turns() {
        let f = ExternalForce {
            force_x_n: 10.0,
            force_y_n: 0.0,
            lateral_compliance_m_s_n: 0.002,
            longitudinal_compliance_m_s_n: 0.001,
            turn_creep_s_rad: 2.0,
            ..ExternalForce::default()
        };
        assert_eq!(f.validate(0.02), Ok(()));
        let body = |theta_rad: f64, omega_rad_s: f64| {
            f.body(
                BodyVelocity {
                    vx_m_s: 0.5,
                    vy_m_s: 0.0,
                    omega_rad_s,
                },
                &TwinState {
                    theta_rad,
                    omega_rad_s,
                    ..TwinState::default()
                },
            )
        };
        // Heading along the force: forward creep c_long·F, none sideways.
        let b = body(0.0, 0.0);
        assert!((b.vx_m_s - 0.51).abs() < 1e-12 && b.vy_m_s.abs() < 1e-12, "{b:?}");
        // Heading +y: the force is on the right, the body creeps right, c_lat·F.
        let b = body(std::f64::consts::FRAC_PI_2, 0.0);
        assert!((b.vx_m_s - 0.5).abs() < 1e-12 && (b.vy_m_s + 0.02).abs() < 1e-12);
        // Turning at 0.5 rad/s either way doubles it (1 + 2·0.5).
        for w in [0.5, -0.5] {
            let b = body(0.0, w);
            assert!((b.vx_m_s - 0.52).abs() < 1e-12, "{b:?}");
        }
        let bad = ExternalForce {
            turn_creep_s_rad: -1.0,
            ..f
        };
        assert_eq!(
            bad.validate(0.02).map_err(|e| e.field),
            Err("turn_creep_s_rad".into())
        );
    }
}
