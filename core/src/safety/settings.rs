//! Limits and timeouts of the safety filter.
use serde::{Deserialize, Serialize};

use crate::settings_error::{positive_finite, SettingsError};

/// An input the command depends on, whose freshness the filter checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyInput {
    /// The lidar cloud (`/livox/lidar`).
    Cloud,
    /// The IMU (`/bno055/imu`).
    Imu,
    /// The odometry (`/dlio/odom_node/odom`).
    Odom,
}

impl SafetyInput {
    /// Every input, in index order.
    pub const ALL: [Self; 3] = [Self::Cloud, Self::Imu, Self::Odom];

    pub(super) fn index(self) -> usize {
        match self {
            Self::Cloud => 0,
            Self::Imu => 1,
            Self::Odom => 2,
        }
    }

    /// Lower-case name, as in the params file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cloud => "cloud",
            Self::Imu => "imu",
            Self::Odom => "odom",
        }
    }
}

/// Safety-filter settings. Defaults are the TerraSentia's (DESIGN.md, "The robot, in
/// numbers") for the speed limits, and conservative guesses for the rates, to be tightened
/// from measurements on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetySettings {
    /// Largest |v|, m/s, forward or backward. Default 1.2 (the reference MPC's bound).
    pub max_v_m_s: f64,
    /// Largest |ω|, rad/s. Default 6.0.
    pub max_omega_rad_s: f64,
    /// Largest |dv/dt|, m/s². Default 1.5 (0 → v_ref 0.6 m/s in 0.4 s).
    pub max_accel_m_s2: f64,
    /// Largest |dω/dt|, rad/s². Default 8.0.
    pub max_angular_accel_rad_s2: f64,
    /// Longest Δt a rate limit is granted, s: after a pause in calls the command still ramps
    /// instead of jumping by `a_max × pause`. Default 0.25 (a bit over the 0.2 s control
    /// period of the reference MPC).
    pub max_rate_dt_s: f64,
    /// Inputs that must be fresh for a non-zero command. Default `[cloud, imu]`, what the
    /// under-canopy policy reads; the waypoint node needs `[odom]`.
    pub required_inputs: Vec<SafetyInput>,
    /// Cloud timeout, s. Default 0.3: three missed scans at 10 Hz.
    pub cloud_timeout_s: f64,
    /// IMU timeout, s. Default 0.1: ten missed samples at 100 Hz.
    pub imu_timeout_s: f64,
    /// Odometry timeout, s. Default 0.2: ten missed samples at 50 Hz.
    pub odom_timeout_s: f64,
}

impl Default for SafetySettings {
    fn default() -> Self {
        Self {
            max_v_m_s: 1.2,
            max_omega_rad_s: 6.0,
            max_accel_m_s2: 1.5,
            max_angular_accel_rad_s2: 8.0,
            max_rate_dt_s: 0.25,
            required_inputs: vec![SafetyInput::Cloud, SafetyInput::Imu],
            cloud_timeout_s: 0.3,
            imu_timeout_s: 0.1,
            odom_timeout_s: 0.2,
        }
    }
}

/// Timeouts longer than this are refused: an hour-long "timeout" is a typo, not a choice.
const MAX_TIMEOUT_S: f64 = 60.0;

impl SafetySettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("max_v_m_s", self.max_v_m_s)?;
        positive_finite("max_omega_rad_s", self.max_omega_rad_s)?;
        positive_finite("max_accel_m_s2", self.max_accel_m_s2)?;
        positive_finite("max_angular_accel_rad_s2", self.max_angular_accel_rad_s2)?;
        positive_finite("max_rate_dt_s", self.max_rate_dt_s)?;
        for input in SafetyInput::ALL {
            let field = format!("{}_timeout_s", input.name());
            let t = self.timeout_s(input);
            positive_finite(&field, t)?;
            if t > MAX_TIMEOUT_S {
                return Err(SettingsError::new(
                    field,
                    format!("must be <= {MAX_TIMEOUT_S} s, found {t}"),
                ));
            }
        }
        Ok(())
    }

    /// The timeout of `input`, s.
    pub fn timeout_s(&self, input: SafetyInput) -> f64 {
        match input {
            SafetyInput::Cloud => self.cloud_timeout_s,
            SafetyInput::Imu => self.imu_timeout_s,
            SafetyInput::Odom => self.odom_timeout_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_partial_files_keep_them() {
        assert_eq!(SafetySettings::default().validate(), Ok(()));
        let s: SafetySettings =
            serde_json::from_str(r#"{"max_v_m_s": 0.8, "required_inputs": ["odom"]}"#)
                .expect("valid");
        assert_eq!(s.max_v_m_s, 0.8);
        assert_eq!(s.required_inputs, vec![SafetyInput::Odom]);
        assert_eq!(s.max_omega_rad_s, 6.0);
        assert!(serde_json::from_str::<SafetySettings>(r#"{"required_inputs": ["gps"]}"#).is_err());
    }

    #[test]
    fn validate_names_the_bad_field() {
        let bad = |f: fn(&mut SafetySettings)| {
            let mut s = SafetySettings::default();
            f(&mut s);
            s.validate().map_err(|e| e.field)
        };
        assert_eq!(bad(|s| s.max_v_m_s = -1.0), Err("max_v_m_s".into()));
        assert_eq!(
            bad(|s| s.max_angular_accel_rad_s2 = f64::NAN),
            Err("max_angular_accel_rad_s2".into())
        );
        assert_eq!(bad(|s| s.imu_timeout_s = 0.0), Err("imu_timeout_s".into()));
        assert_eq!(
            bad(|s| s.odom_timeout_s = 1e9),
            Err("odom_timeout_s".into())
        );
    }
}
