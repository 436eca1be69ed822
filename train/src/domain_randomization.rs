//! Domain randomization of the thesis: what is drawn per environment and episode.
//!
//! Stage I: spawn pose, wheel friction (→ slip), a random constant force, sudden impulse
//! torques. Stage II agricultural tasks, in addition: LiDAR noise, row pose, obstacle diameter
//! (unperceivable: the policy never sees it, only its effect on the scan). Every draw comes
//! from the RNG passed in, so a seed fixes the episode.
use std::f64::consts::PI;

use phantom_core::twin::effects::{ExternalForce, WheelSlip};
use phantom_core::twin::{Effect, EffectName};
use phantom_core::world::{FieldSettings, LidarSettings, Pose2};
use phantom_core::SettingsError;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Ranges `[min, max]` drawn uniformly (a range with min = max is a constant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DomainRandomization {
    /// Spawn distance before the rows' start along the corridor, m. Default [0.2, 1.0].
    pub spawn_back_m: [f64; 2],
    /// Spawn offset across the corridor, m. Default [-0.1, 0.1].
    pub spawn_lateral_m: [f64; 2],
    /// Spawn heading relative to the rows, rad. Default [-0.3, 0.3].
    pub spawn_heading_rad: [f64; 2],
    /// Wheel–ground friction coefficient μ. Default [0.4, 1.0].
    pub wheel_friction: [f64; 2],
    /// Forward slip per unit of friction lost: `η_v = 1 − k_v·(1 − μ)`. Default 0.3.
    pub slip_v_per_friction: f64,
    /// Yaw slip per unit of friction lost: `η_ω = 1 − k_ω·(1 − μ)` (skid-steer turning
    /// depends on lateral scrubbing, more than driving straight does). Default 0.5.
    pub slip_omega_per_friction: f64,
    /// Magnitude of the constant external force, N, in a uniform random direction.
    /// Default [0, 5].
    pub constant_force_n: [f64; 2],
    /// Mean rate of sudden impulse torques (Poisson), 1/s. Default 0.2.
    pub impulse_rate_hz: f64,
    /// Yaw-rate kick of one impulse torque (J/I), rad/s, random sign. Default [0.2, 1.0].
    pub impulse_yaw_rate_rad_s: [f64; 2],
    /// LiDAR range noise standard deviation, m. Default [0.0, 0.03].
    pub lidar_noise_std_m: [f64; 2],
    /// LiDAR dropout probability. Default [0.0, 0.1].
    pub lidar_dropout: [f64; 2],
    /// Row heading in the world, rad. Default [-π, π].
    pub row_heading_rad: [f64; 2],
    /// Row origin offset in x and y, m. Default [-1, 1].
    pub row_offset_m: [f64; 2],
    /// Row curvature, 1/m. Default [-0.02, 0.02].
    pub row_curvature_per_m: [f64; 2],
    /// Obstacle diameter, m. Default [0.05, 0.30].
    pub obstacle_diameter_m: [f64; 2],
}

impl Default for DomainRandomization {
    fn default() -> Self {
        Self {
            spawn_back_m: [0.2, 1.0],
            spawn_lateral_m: [-0.1, 0.1],
            spawn_heading_rad: [-0.3, 0.3],
            wheel_friction: [0.4, 1.0],
            slip_v_per_friction: 0.3,
            slip_omega_per_friction: 0.5,
            constant_force_n: [0.0, 5.0],
            impulse_rate_hz: 0.2,
            impulse_yaw_rate_rad_s: [0.2, 1.0],
            lidar_noise_std_m: [0.0, 0.03],
            lidar_dropout: [0.0, 0.1],
            row_heading_rad: [-PI, PI],
            row_offset_m: [-1.0, 1.0],
            row_curvature_per_m: [-0.02, 0.02],
            obstacle_diameter_m: [0.05, 0.30],
        }
    }
}

/// What one environment drew for an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvDraw {
    /// Spawn distance before the rows, across-corridor offset, heading offset (m, m, rad).
    pub spawn: [f64; 3],
    /// Wheel friction μ.
    pub friction: f64,
    /// The slip it causes.
    pub slip: WheelSlip,
    /// The constant force (world frame).
    pub force: ExternalForce,
    /// Impulse rate, 1/s.
    pub impulse_rate_hz: f64,
    /// LiDAR noise std, m.
    pub lidar_noise_std_m: f64,
    /// LiDAR dropout probability.
    pub lidar_dropout: f64,
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Checks each `(name, [lo, hi], min, max)`: finite, `min <= lo <= hi <= max`; the error names
/// the first that is not.
pub(crate) fn check_ranges(ranges: &[(&str, [f64; 2], f64, f64)]) -> Result<(), SettingsError> {
    for &(name, [lo, hi], min, max) in ranges {
        if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
            return Err(SettingsError::new(
                name,
                format!("must be [min, max] with {min} <= min <= max <= {max}, found [{lo}, {hi}]"),
            ));
        }
    }
    Ok(())
}

/// Checks each `(name, value, min, max)`: finite and within `[min, max]`.
pub(crate) fn check_scalars(values: &[(&str, f64, f64, f64)]) -> Result<(), SettingsError> {
    for &(name, v, min, max) in values {
        if !(v.is_finite() && (min..=max).contains(&v)) {
            return Err(SettingsError::new(
                name,
                format!("must be in [{min}, {max}], found {v}"),
            ));
        }
    }
    Ok(())
}

impl DomainRandomization {
    /// Checks every range; the error names the first bad field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let ranges = [
            (
                "spawn_back_m",
                self.spawn_back_m,
                f64::NEG_INFINITY,
                f64::INFINITY,
            ),
            (
                "spawn_lateral_m",
                self.spawn_lateral_m,
                f64::NEG_INFINITY,
                f64::INFINITY,
            ),
            ("spawn_heading_rad", self.spawn_heading_rad, -PI, PI),
            ("wheel_friction", self.wheel_friction, 0.0, 2.0),
            ("constant_force_n", self.constant_force_n, 0.0, 1e3),
            (
                "impulse_yaw_rate_rad_s",
                self.impulse_yaw_rate_rad_s,
                0.0,
                10.0,
            ),
            ("lidar_noise_std_m", self.lidar_noise_std_m, 0.0, 1.0),
            ("lidar_dropout", self.lidar_dropout, 0.0, 0.99),
            ("row_heading_rad", self.row_heading_rad, -PI, PI),
            ("row_offset_m", self.row_offset_m, -1e3, 1e3),
            ("row_curvature_per_m", self.row_curvature_per_m, -1.0, 1.0),
            ("obstacle_diameter_m", self.obstacle_diameter_m, 0.0, 5.0),
        ];
        check_ranges(&ranges)?;
        check_scalars(&[
            ("slip_v_per_friction", self.slip_v_per_friction, 0.0, 0.9),
            (
                "slip_omega_per_friction",
                self.slip_omega_per_friction,
                0.0,
                0.9,
            ),
            ("impulse_rate_hz", self.impulse_rate_hz, 0.0, 1e6),
        ])
    }

    /// Draws one environment's episode parameters.
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> EnvDraw {
        let spawn = [
            uniform(rng, self.spawn_back_m),
            uniform(rng, self.spawn_lateral_m),
            uniform(rng, self.spawn_heading_rad),
        ];
        let friction = uniform(rng, self.wheel_friction);
        let lost = (1.0 - friction).max(0.0);
        let slip = WheelSlip {
            v_efficiency: 1.0 - self.slip_v_per_friction * lost,
            omega_efficiency: 1.0 - self.slip_omega_per_friction * lost,
        };
        let magnitude = uniform(rng, self.constant_force_n);
        let direction = uniform(rng, [-PI, PI]);
        let force = ExternalForce {
            force_x_n: magnitude * direction.cos(),
            force_y_n: magnitude * direction.sin(),
            ..ExternalForce::default()
        };
        EnvDraw {
            spawn,
            friction,
            slip,
            force,
            impulse_rate_hz: self.impulse_rate_hz,
            lidar_noise_std_m: uniform(rng, self.lidar_noise_std_m),
            lidar_dropout: uniform(rng, self.lidar_dropout),
        }
    }

    /// A field layout with the row pose, curvature and obstacle diameter drawn.
    pub fn field<R: Rng + ?Sized>(&self, base: &FieldSettings, rng: &mut R) -> FieldSettings {
        let mut f = base.clone();
        f.pose = Pose2 {
            x_m: base.pose.x_m + uniform(rng, self.row_offset_m),
            y_m: base.pose.y_m + uniform(rng, self.row_offset_m),
            theta_rad: base.pose.theta_rad + uniform(rng, self.row_heading_rad),
        };
        f.row_curvature_per_m = uniform(rng, self.row_curvature_per_m);
        f.obstacles.diameter_m = self.obstacle_diameter_m;
        f
    }

    /// The twin's effect chain with this draw's slip and force (replacing any already there).
    pub fn effects(&self, base: &[Effect], draw: &EnvDraw) -> Vec<Effect> {
        let mut effects: Vec<Effect> = base
            .iter()
            .filter(|e| !matches!(e.name(), EffectName::WheelSlip | EffectName::ExternalForce))
            .cloned()
            .collect();
        effects.push(Effect::ExternalForce(draw.force.clone()));
        effects.push(Effect::WheelSlip(draw.slip.clone()));
        effects
    }

    /// The LiDAR settings with this draw's noise and dropout.
    pub fn lidar(&self, base: &LidarSettings, draw: &EnvDraw) -> LidarSettings {
        LidarSettings {
            range_noise_std_m: draw.lidar_noise_std_m,
            dropout_probability: draw.lidar_dropout,
            ..base.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn defaults_are_valid_and_bad_fields_are_named() {
        assert_eq!(DomainRandomization::default().validate(), Ok(()));
        let d = DomainRandomization {
            wheel_friction: [1.0, 0.5],
            ..DomainRandomization::default()
        };
        assert_eq!(
            d.validate().map_err(|e| e.field),
            Err("wheel_friction".into())
        );
        let d = DomainRandomization {
            impulse_rate_hz: -1.0,
            ..DomainRandomization::default()
        };
        assert_eq!(
            d.validate().map_err(|e| e.field),
            Err("impulse_rate_hz".into())
        );
    }

    #[test]
    fn draws_stay_in_range_and_slip_follows_friction() {
        let d = DomainRandomization::default();
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        for _ in 0..1000 {
            let e = d.draw(&mut rng);
            assert!((0.4..=1.0).contains(&e.friction));
            let expect = 1.0 - 0.3 * (1.0 - e.friction);
            assert!((e.slip.v_efficiency - expect).abs() < 1e-12);
            assert!(e.slip.omega_efficiency <= e.slip.v_efficiency);
            assert!(e.force.force_x_n.hypot(e.force.force_y_n) <= 5.0 + 1e-12);
            assert!((0.0..=0.1).contains(&e.lidar_dropout));
            assert!(e.spawn[2].abs() <= 0.3);
        }
        let f = d.field(&FieldSettings::default(), &mut rng);
        assert_eq!(f.validate(), Ok(()));
        assert!(f.row_curvature_per_m.abs() <= 0.02);
    }
}
