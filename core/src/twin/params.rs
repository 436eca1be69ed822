//! Loading and checking [`TwinParams`] (the struct itself is generated with the effect
//! registry, one sub-map per effect). Core does no I/O: the caller reads `params/twin.yaml` and
//! hands over the parsed `ros__parameters` value.
use super::effect::TwinEffect;
pub use super::effects::TwinParams;
use super::effects::{Effect, EffectName};
use crate::settings_error::{positive_finite, SettingsError};

/// Default integration step, s.
pub(super) const DEFAULT_DT_S: f64 = 0.02;

/// The default effect chain: what the thesis corrected in its twin (lag, ω gain, bias) plus
/// the platform's limits.
pub(super) fn default_effects() -> Vec<EffectName> {
    vec![
        EffectName::VelocityLimit,
        EffectName::OmegaGain,
        EffectName::YawBias,
        EffectName::FirstOrderLag,
        EffectName::AccelerationLimit,
    ]
}

impl TwinParams {
    /// Checks every field of the effects in use; the error names the first bad one, e.g.
    /// `first_order_lag.tau_v_s`.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("dt_s", self.dt_s)?;
        for (i, name) in self.effects.iter().enumerate() {
            if self.effects[..i].contains(name) {
                return Err(SettingsError::new(
                    format!("effects[{i}]"),
                    format!("`{}` is listed twice", name.as_str()),
                ));
            }
            self.effect(*name).validate(self.dt_s)?;
        }
        Ok(())
    }

    /// The effect chain in list order, after [`validate`](Self::validate).
    pub fn build_effects(&self) -> Result<Vec<Effect>, SettingsError> {
        self.validate()?;
        Ok(self.effects.iter().map(|n| self.effect(*n)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(TwinParams::default().validate(), Ok(()));
    }

    /// The shipped file parses, is complete (no unknown fields) and is the documented default.
    #[test]
    fn params_file_parses_and_matches_defaults() {
        let text = include_str!("../../../params/twin.yaml");
        let doc: serde_norway::Value = serde_norway::from_str(text).expect("valid YAML");
        let section = doc
            .get("twin")
            .and_then(|t| t.get("ros__parameters"))
            .expect("twin.ros__parameters");
        let p: TwinParams = serde_norway::from_value(section.clone()).expect("valid params");
        assert_eq!(p.validate(), Ok(()));
        assert_eq!(p, TwinParams::default());
    }

    #[test]
    fn partial_map_keeps_defaults_and_unknown_is_rejected() {
        let p: TwinParams =
            serde_json::from_str(r#"{"effects": ["omega_gain"], "omega_gain": {"gain": 0.6}}"#)
                .expect("valid");
        assert_eq!(p.effects, vec![EffectName::OmegaGain]);
        assert_eq!(p.omega_gain.gain, 0.6);
        assert_eq!(p.dt_s, DEFAULT_DT_S);
        assert!(serde_json::from_str::<TwinParams>(r#"{"effects": ["warp_drive"]}"#).is_err());
        assert!(serde_json::from_str::<TwinParams>(r#"{"omega_gain": {"gian": 1.0}}"#).is_err());
    }

    #[test]
    fn validate_names_the_bad_field() {
        let bad = |f: fn(&mut TwinParams)| {
            let mut p = TwinParams::default();
            f(&mut p);
            p.validate().map_err(|e| e.field)
        };
        assert_eq!(bad(|p| p.dt_s = 0.0), Err("dt_s".into()));
        assert_eq!(
            bad(|p| p.first_order_lag.tau_v_s = 0.001),
            Err("first_order_lag.tau_v_s".into())
        );
        assert_eq!(
            bad(|p| p.omega_gain.gain = -1.0),
            Err("omega_gain.gain".into())
        );
        assert_eq!(
            bad(|p| p.effects.push(EffectName::OmegaGain)),
            Err("effects[5]".into())
        );
        // An effect not in use is not checked.
        assert_eq!(bad(|p| p.wheel_slip.v_efficiency = -3.0), Ok(()));
    }
}
