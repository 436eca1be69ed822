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
    /// Parses a twin params file's text (`twin: ros__parameters: {...}`, as the package's
    /// `params/twin.yaml` and `phantom sysid --out` write it) and checks it. The caller reads
    /// the file.
    pub fn from_params_file(text: &str) -> Result<Self, SettingsError> {
        let bad = |reason: String| SettingsError::new("twin.ros__parameters", reason);
        let doc: serde_norway::Value =
            serde_norway::from_str(text).map_err(|e| bad(format!("not YAML: {e}")))?;
        let section = doc
            .get("twin")
            .and_then(|t| t.get("ros__parameters"))
            .ok_or_else(|| bad("no `twin: ros__parameters:` section".into()))?;
        let params: Self =
            serde_norway::from_value(section.clone()).map_err(|e| bad(e.to_string()))?;
        params.validate()?;
        Ok(params)
    }

    /// Checks every field of the effects in use, and the `uncertainty` ranges; the error names
    /// the first bad one, e.g. `first_order_lag.tau_v_s` or `uncertainty.omega_gain.gain`.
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
        super::uncertainty::check(&self.uncertainty, |n| self.effect(n), self.dt_s)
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

    /// The `uncertainty:` section is optional, round-trips through YAML, and is checked like
    /// the rest: an unknown effect or field, a reversed range, one that leaves out the value,
    /// and a bound the effect would refuse are errors naming `uncertainty.<effect>.<field>`.
    #[test]
    fn a_draw_sets_only_the_parameters_with_ranges() {
        let mut p = TwinParams::default();
        assert_eq!(p.drawn_within_uncertainty(|_| unreachable!("no ranges")), p);
        p.uncertainty
            .insert(EffectName::FirstOrderLag, "tau_omega_s", [0.1, 0.3]);
        let d = p.drawn_within_uncertainty(|[lo, hi]| 0.5 * (lo + hi) + 0.05);
        assert_eq!(d.first_order_lag.tau_omega_s, 0.25);
        assert_eq!(d.first_order_lag.tau_v_s, p.first_order_lag.tau_v_s);
        assert_eq!(
            (d.omega_gain, d.uncertainty.clone()),
            (p.omega_gain, p.uncertainty.clone())
        );
    }

    #[test]
    fn a_draw_puts_a_clock_term_at_a_moment_of_the_recorded_span() {
        use crate::twin::effects::{ResidualTerms, Term, TermChannel, TermFeature};
        use crate::twin::{Twin, TwinInput};
        let mut p = TwinParams {
            effects: vec![EffectName::ResidualTerms],
            ..TwinParams::default()
        };
        p.residual_terms = ResidualTerms {
            terms: vec![Term {
                channel: TermChannel::V,
                feature: TermFeature::VCmdTime,
                coefficient: -0.0025,
                ci95: None,
            }],
            time_span_s: 120.0,
            clock_s: None,
        };
        // Undrawn: the span's end (70 % of the command); drawn at the span's middle: 85 %.
        let d = p.drawn_within_uncertainty(|[lo, hi]| 0.5 * (lo + hi));
        assert_eq!(d.residual_terms.tau(), 60.0);
        let target = |p: &TwinParams| {
            let mut twin = Twin::new(p).expect("valid");
            twin.step(TwinInput::new(1.0, 0.0), 0.02).v_m_s
        };
        assert!((target(&p) - 0.7).abs() < 1e-9, "{}", target(&p));
        assert!((target(&d) - 0.85).abs() < 1e-9, "{}", target(&d));
    }

    #[test]
    fn uncertainty_round_trips_and_is_checked() {
        let mut p = TwinParams::default();
        p.uncertainty
            .insert(EffectName::OmegaGain, "gain", [0.43, 0.71]);
        p.uncertainty
            .insert(EffectName::FirstOrderLag, "tau_omega_s", [0.15, 0.3]);
        assert_eq!(p.validate(), Ok(()));
        let yaml = serde_norway::to_string(&p).expect("serialises");
        assert!(
            yaml.contains("uncertainty:\n  omega_gain:\n    gain:"),
            "{yaml}"
        );
        let back: TwinParams = serde_norway::from_str(&yaml).expect("parses");
        assert_eq!(back, p);
        let plain = serde_norway::to_string(&TwinParams::default()).expect("serialises");
        assert!(!plain.contains("uncertainty"), "{plain}");

        let parse = |text: &str| serde_norway::from_str::<TwinParams>(text);
        assert!(parse("uncertainty: {warp_drive: {gain: [0, 1]}}").is_err());
        assert!(parse("uncertainty: {omega_gain: {gain: [0.5]}}").is_err());
        let field = |text: &str| {
            parse(text)
                .expect("parses")
                .validate()
                .map_err(|e| (e.field, e.reason))
        };
        let gian = field("uncertainty: {omega_gain: {gian: [0.5, 0.8]}}").expect_err("typo");
        assert_eq!(gian.0, "uncertainty.omega_gain.gian");
        assert!(
            gian.1
                .contains("no numeric parameter `gian` (it has: gain)"),
            "{}",
            gian.1
        );
        let reversed =
            field("uncertainty: {omega_gain: {gain: [0.8, 0.5]}}").expect_err("reversed");
        assert!(reversed.1.contains("lo <= hi"), "{}", reversed.1);
        let outside = field("uncertainty: {omega_gain: {gain: [0.3, 0.5]}}").expect_err("outside");
        assert!(
            outside.1.contains("does not contain omega_gain.gain = 0.7"),
            "{}",
            outside.1
        );
        let invalid = field("uncertainty: {omega_gain: {gain: [-0.1, 0.8]}}").expect_err("< 0");
        assert!(
            invalid.1.starts_with("lo bound -0.1: must be in (0, 2]"),
            "{}",
            invalid.1
        );
    }
}
