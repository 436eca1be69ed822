//! Settings of the NMPC waypoint follower, and the params file's named configurations.
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::model::LagModelParams;
use crate::settings_error::{finite, nonnegative_finite, positive_finite, SettingsError};

/// How many SQP iterations a control step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SqpMode {
    /// Real-time iteration: one QP per step, linearized at the shifted previous solution.
    Rti,
    /// SQP iterated until the largest change of any variable is below
    /// `converge_step_tolerance` (or `converge_max_iterations` QPs).
    Converge,
}

/// NMPC settings. Defaults are the TerraSentia reference MPC's where it had one (dt 0.2 s,
/// horizon 15, v_ref 0.6 m/s, v ≤ 1.2 m/s, |ω| ≤ 6 rad/s) and tuned guesses elsewhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NmpcSettings {
    /// Control period and shooting interval, s. Default 0.2.
    pub dt_s: f64,
    /// Number of shooting intervals N. Default 15.
    pub horizon: usize,
    /// Substeps per shooting interval of the prediction's position quadrature (the lag and
    /// heading are exact at any step, see [`super::model`]). Default 2.
    pub integrator_substeps: usize,
    /// Cruise speed of the reference path, m/s; also its sample spacing `v_ref·dt`. Default 0.6.
    pub v_ref_m_s: f64,
    /// Lower bound on v_cmd, m/s; must be ≤ 0 so braking to rest is feasible. Default 0.0.
    pub v_min_m_s: f64,
    /// Upper bound on v_cmd, m/s. Default 1.2.
    pub v_max_m_s: f64,
    /// Bound on |ω_cmd|, rad/s. Default 6.0.
    pub omega_max_rad_s: f64,
    /// Bound on |Δv_cmd| per step divided by dt, m/s². Default 1.5.
    pub max_accel_m_s2: f64,
    /// Bound on |Δω_cmd| per step divided by dt, rad/s². Default 8.0.
    pub max_angular_accel_rad_s2: f64,
    /// Stage weight on squared position error, 1/m². Default 10.
    pub w_position: f64,
    /// Stage weight on squared heading error, 1/rad². Default 1.
    pub w_heading: f64,
    /// Stage weight on squared speed error `v − v_ref`, s²/m². Default 1.
    pub w_speed: f64,
    /// Effort weight on `(v_cmd − v_ref)²`, s²/m². Default 0.1.
    pub w_v_cmd: f64,
    /// Effort weight on `ω_cmd²`, s²/rad². Default 0.1.
    pub w_omega_cmd: f64,
    /// Rate weight on `(v_cmd,k − v_cmd,k−1)²`, s²/m². Default 1.
    pub w_dv_cmd: f64,
    /// Rate weight on `(ω_cmd,k − ω_cmd,k−1)²`, s²/rad². Default 0.2.
    pub w_domega_cmd: f64,
    /// Terminal weight on squared position error, 1/m². Default 20.
    pub w_terminal_position: f64,
    /// Terminal weight on squared heading error, 1/rad². Default 2.
    pub w_terminal_heading: f64,
    /// Terminal weight on squared speed error, s²/m². Default 1.
    pub w_terminal_speed: f64,
    /// The prediction model's parameters.
    pub model: LagModelParams,
    /// SQP iterations per control step. Default `rti`.
    pub mode: SqpMode,
    /// Most QPs per step in `converge` mode. Default 50.
    pub converge_max_iterations: usize,
    /// `converge` stops when no variable moved more than this (units of that variable).
    /// Default 1e-7.
    pub converge_step_tolerance: f64,
    /// Wall-clock limit of one QP solve, s (clarabel `time_limit`). Default 0.1 (half the
    /// control period).
    pub qp_time_limit_s: f64,
    /// Most interior-point iterations of one QP solve. Default 100.
    pub qp_max_iterations: u32,
    /// How many reference samples ahead of the last projection the closest-point search
    /// looks. Default 30 (six seconds of path at the default speed and period).
    pub projection_lookahead: usize,
    /// Distance to the last waypoint at which the path counts as done, m. Default 0.15.
    pub goal_tolerance_m: f64,
    /// A gap between calls longer than this drops the warm start, s. Default 1.0.
    pub stale_after_s: f64,
}

impl Default for NmpcSettings {
    fn default() -> Self {
        Self {
            dt_s: 0.2,
            horizon: 15,
            integrator_substeps: 2,
            v_ref_m_s: 0.6,
            v_min_m_s: 0.0,
            v_max_m_s: 1.2,
            omega_max_rad_s: 6.0,
            max_accel_m_s2: 1.5,
            max_angular_accel_rad_s2: 8.0,
            w_position: 10.0,
            w_heading: 1.0,
            w_speed: 1.0,
            w_v_cmd: 0.1,
            w_omega_cmd: 0.1,
            w_dv_cmd: 1.0,
            w_domega_cmd: 0.2,
            w_terminal_position: 20.0,
            w_terminal_heading: 2.0,
            w_terminal_speed: 1.0,
            model: LagModelParams::default(),
            mode: SqpMode::Rti,
            converge_max_iterations: 50,
            converge_step_tolerance: 1e-7,
            qp_time_limit_s: 0.1,
            qp_max_iterations: 100,
            projection_lookahead: 30,
            goal_tolerance_m: 0.15,
            stale_after_s: 1.0,
        }
    }
}

/// Horizons longer than this are refused (the QP grows linearly; 200 × 0.2 s is 40 s ahead).
const MAX_HORIZON: usize = 200;

fn count(field: &str, value: usize, max: usize) -> Result<(), SettingsError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(SettingsError::new(
            field,
            format!("must be in 1..={max}, found {value}"),
        ))
    }
}

impl NmpcSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("dt_s", self.dt_s)?;
        count("horizon", self.horizon, MAX_HORIZON)?;
        count("integrator_substeps", self.integrator_substeps, 100)?;
        positive_finite("v_ref_m_s", self.v_ref_m_s)?;
        finite("v_min_m_s", self.v_min_m_s)?;
        if self.v_min_m_s > 0.0 {
            return Err(SettingsError::new(
                "v_min_m_s",
                format!(
                    "must be <= 0 so the robot can brake to rest, found {}",
                    self.v_min_m_s
                ),
            ));
        }
        positive_finite("v_max_m_s", self.v_max_m_s)?;
        if self.v_ref_m_s > self.v_max_m_s {
            return Err(SettingsError::new(
                "v_ref_m_s",
                format!(
                    "must be <= v_max_m_s ({}), found {}",
                    self.v_max_m_s, self.v_ref_m_s
                ),
            ));
        }
        positive_finite("omega_max_rad_s", self.omega_max_rad_s)?;
        positive_finite("max_accel_m_s2", self.max_accel_m_s2)?;
        positive_finite("max_angular_accel_rad_s2", self.max_angular_accel_rad_s2)?;
        for (field, w) in [
            ("w_position", self.w_position),
            ("w_heading", self.w_heading),
            ("w_speed", self.w_speed),
            ("w_v_cmd", self.w_v_cmd),
            ("w_omega_cmd", self.w_omega_cmd),
            ("w_dv_cmd", self.w_dv_cmd),
            ("w_domega_cmd", self.w_domega_cmd),
            ("w_terminal_position", self.w_terminal_position),
            ("w_terminal_heading", self.w_terminal_heading),
            ("w_terminal_speed", self.w_terminal_speed),
        ] {
            nonnegative_finite(field, w)?;
        }
        // The QP must be strictly convex in the inputs so its solution is unique.
        if self.w_v_cmd + self.w_dv_cmd <= 0.0 {
            return Err(SettingsError::new(
                "w_v_cmd",
                "w_v_cmd + w_dv_cmd must be > 0 (v_cmd would be unpenalized)",
            ));
        }
        if self.w_omega_cmd + self.w_domega_cmd <= 0.0 {
            return Err(SettingsError::new(
                "w_omega_cmd",
                "w_omega_cmd + w_domega_cmd must be > 0 (ω_cmd would be unpenalized)",
            ));
        }
        self.model.validate().map_err(|e| SettingsError {
            field: format!("model.{}", e.field),
            reason: e.reason,
        })?;
        count(
            "converge_max_iterations",
            self.converge_max_iterations,
            1000,
        )?;
        positive_finite("converge_step_tolerance", self.converge_step_tolerance)?;
        positive_finite("qp_time_limit_s", self.qp_time_limit_s)?;
        count("qp_max_iterations", self.qp_max_iterations as usize, 10_000)?;
        count("projection_lookahead", self.projection_lookahead, 100_000)?;
        positive_finite("goal_tolerance_m", self.goal_tolerance_m)?;
        positive_finite("stale_after_s", self.stale_after_s)?;
        Ok(())
    }

    /// Largest |Δv_cmd| between consecutive steps, m/s.
    pub fn dv_max_m_s(&self) -> f64 {
        self.max_accel_m_s2 * self.dt_s
    }

    /// Largest |Δω_cmd| between consecutive steps, rad/s.
    pub fn domega_max_rad_s(&self) -> f64 {
        self.max_angular_accel_rad_s2 * self.dt_s
    }

    /// Spacing of the reference path's samples, m.
    pub fn reference_spacing_m(&self) -> f64 {
        self.v_ref_m_s * self.dt_s
    }

    /// These settings calibrated with a twin (what `phantom sysid` writes): the prediction
    /// model from its effects ([`LagModelParams::from_twin`]: lag, delay, gain, bias,
    /// asymmetry, speed slip), and its limits as the QP's constraints, never looser than
    /// these settings' own. A `velocity_limit` bounds the command (its ω bound divided by the
    /// yaw-rate gain ahead of it in the chain, the limit being on the target); an
    /// `acceleration_limit`, which bounds how fast the robot's velocities change, bounds the
    /// command's rate (its α divided by the whole chain's gain), so the plan stays one the
    /// robot can follow. `v_ref_m_s` is lowered to a lowered `v_max_m_s`.
    pub fn with_twin(&self, twin: &crate::twin::TwinParams) -> Self {
        use crate::twin::EffectName;
        let mut s = self.clone();
        s.model = LagModelParams::from_twin(twin);
        let mut gain = 1.0;
        for e in &twin.effects {
            match e {
                EffectName::OmegaGain => gain *= twin.omega_gain.gain,
                EffectName::VelocityLimit => {
                    let l = &twin.velocity_limit;
                    s.v_max_m_s = s.v_max_m_s.min(l.v_max_m_s);
                    s.v_min_m_s = s.v_min_m_s.max(l.v_min_m_s).min(0.0);
                    s.omega_max_rad_s = s.omega_max_rad_s.min(l.omega_max_rad_s / gain);
                }
                EffectName::AccelerationLimit => {
                    let l = &twin.acceleration_limit;
                    s.max_accel_m_s2 = s.max_accel_m_s2.min(l.a_max_m_s2);
                    s.max_angular_accel_rad_s2 = s
                        .max_angular_accel_rad_s2
                        .min(l.alpha_max_rad_s2 / s.model.omega_gain);
                }
                _ => {}
            }
        }
        s.v_ref_m_s = s.v_ref_m_s.min(s.v_max_m_s);
        s
    }
}

/// The `nmpc_expert` node's `ros__parameters` as far as the expert is concerned: named
/// configurations and which one runs. Keys the node itself reads (topics, bag path) may sit
/// beside these and are ignored here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NmpcExpertParams {
    /// Name of the configuration to run. Default `baseline`.
    pub config: String,
    /// Named configurations; a missing field takes its [`NmpcSettings`] default.
    pub configs: BTreeMap<String, NmpcSettings>,
    /// Predict with the twin's effects and constrain with its limits (`params/twin.yaml`, what
    /// `phantom sysid` calibrates; [`NmpcSettings::with_twin`]) instead of each
    /// configuration's own `model` and bounds. Default false: the bundled models were trained
    /// on demonstrations with the configurations' own models.
    pub model_from_twin: bool,
}

impl Default for NmpcExpertParams {
    fn default() -> Self {
        Self {
            config: "baseline".into(),
            configs: BTreeMap::from([("baseline".to_string(), NmpcSettings::default())]),
            model_from_twin: false,
        }
    }
}

impl NmpcExpertParams {
    /// Checks that `config` names an entry and every entry is valid; fields are named
    /// `configs.NAME.field`.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if !self.configs.contains_key(&self.config) {
            return Err(SettingsError::new(
                "config",
                format!(
                    "names no entry of `configs` (found `{}`, have {:?})",
                    self.config,
                    self.configs.keys().collect::<Vec<_>>()
                ),
            ));
        }
        for (name, s) in &self.configs {
            s.validate().map_err(|e| SettingsError {
                field: format!("configs.{name}.{}", e.field),
                reason: e.reason,
            })?;
        }
        Ok(())
    }

    /// With `model_from_twin`, calibrates every configuration with the twin
    /// ([`NmpcSettings::with_twin`]).
    pub fn apply_twin(&mut self, twin: &crate::twin::TwinParams) {
        if self.model_from_twin {
            for s in self.configs.values_mut() {
                *s = s.with_twin(twin);
            }
        }
    }

    /// The selected configuration.
    pub fn selected(&self) -> Option<&NmpcSettings> {
        self.configs.get(&self.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_partial_files_keep_them() {
        assert_eq!(NmpcSettings::default().validate(), Ok(()));
        let s: NmpcSettings = serde_json::from_str(
            r#"{"horizon": 20, "model": {"tau_v_s": 0.3}, "mode": "converge"}"#,
        )
        .expect("valid");
        assert_eq!(s.horizon, 20);
        assert_eq!(s.model.tau_v_s, 0.3);
        assert_eq!(s.model.tau_omega_s, 0.15);
        assert_eq!(s.mode, SqpMode::Converge);
        assert!(serde_json::from_str::<NmpcSettings>(r#"{"horizn": 20}"#).is_err());
    }

    #[test]
    fn validate_names_the_bad_field() {
        let bad = |f: fn(&mut NmpcSettings)| {
            let mut s = NmpcSettings::default();
            f(&mut s);
            s.validate().map_err(|e| e.field)
        };
        assert_eq!(bad(|s| s.horizon = 0), Err("horizon".into()));
        assert_eq!(bad(|s| s.v_min_m_s = 0.1), Err("v_min_m_s".into()));
        assert_eq!(bad(|s| s.v_ref_m_s = 2.0), Err("v_ref_m_s".into()));
        assert_eq!(bad(|s| s.w_heading = f64::NAN), Err("w_heading".into()));
        assert_eq!(
            bad(|s| s.model.tau_omega_s = -0.01),
            Err("model.tau_omega_s".into())
        );
        assert_eq!(bad(|s| s.model.tau_omega_s = 0.0), Ok(()));
        assert_eq!(bad(|s| s.model.delay_s = 2.5), Err("model.delay_s".into()));
        let mut p = NmpcExpertParams {
            config: "nope".into(),
            ..NmpcExpertParams::default()
        };
        assert_eq!(p.validate().map_err(|e| e.field), Err("config".into()));
        p.config = "baseline".into();
        p.configs.insert(
            "x".into(),
            NmpcSettings {
                dt_s: -1.0,
                ..NmpcSettings::default()
            },
        );
        assert_eq!(
            p.validate().map_err(|e| e.field),
            Err("configs.x.dt_s".into())
        );
    }

    #[test]
    fn model_from_twin_takes_the_twins_effects_and_limits_for_every_configuration() {
        let mut twin = crate::twin::TwinParams::default();
        twin.first_order_lag.tau_v_s = 0.31;
        twin.first_order_lag.tau_omega_s = 0.0;
        twin.omega_gain.gain = 0.62;
        twin.velocity_limit.v_max_m_s = 0.5;
        twin.velocity_limit.omega_max_rad_s = 2.0;
        twin.acceleration_limit.a_max_m_s2 = 0.8;
        twin.acceleration_limit.alpha_max_rad_s2 = 3.1;
        let mut p = NmpcExpertParams::default();
        p.configs.insert("fast".into(), NmpcSettings::default());
        let own = p.clone();
        p.apply_twin(&twin);
        assert_eq!(p, own, "off by default");
        p.model_from_twin = true;
        p.apply_twin(&twin);
        for s in p.configs.values() {
            assert_eq!(s.model.tau_v_s, 0.31);
            // τ = 0 is an ideal axis in the twin, and the exact lag takes it as is.
            assert_eq!(s.model.tau_omega_s, 0.0);
            assert_eq!(s.model.omega_gain, 0.62);
            // The twin's limits bound the command: the velocity limit comes before the gain in
            // the default chain, so it is on the command itself.
            assert_eq!(
                (s.v_max_m_s, s.v_ref_m_s, s.omega_max_rad_s),
                (0.5, 0.5, 2.0)
            );
            assert_eq!(s.max_accel_m_s2, 0.8);
            assert!((s.max_angular_accel_rad_s2 - 3.1 / 0.62).abs() < 1e-12);
        }
        assert!(p.validate().is_ok());
        // Looser twin limits leave the configuration's own.
        let loose = crate::twin::TwinParams::default();
        let s = NmpcSettings::default().with_twin(&loose);
        assert_eq!((s.v_max_m_s, s.omega_max_rad_s), (1.2, 6.0));
        assert_eq!((s.max_accel_m_s2, s.max_angular_accel_rad_s2), (1.5, 8.0));
        // Effects not in the chain are ideal.
        twin.effects.clear();
        let m = super::super::model::LagModelParams::from_twin(&twin);
        assert_eq!(m.omega_gain, 1.0);
        assert_eq!((m.tau_v_s, m.tau_omega_s, m.delay_s), (0.0, 0.0, 0.0));
    }
}
