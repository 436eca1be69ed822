//! The `uncertainty:` section of the twin parameters: a range per identified parameter, laid
//! out like the effects' own sub-maps (`uncertainty: {omega_gain: {gain: [0.43, 0.46]}}`), so
//! ROS 2's dotted flattening names it `uncertainty.omega_gain.gain` beside `omega_gain.gain`.
//!
//! `phantom sysid` writes it (95 % intervals, spanning every bag's when it fits several);
//! domain randomization reads it as the range to draw each parameter from, centred on the
//! parameter's own value. A file without it loads unchanged.
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::effect::TwinEffect;
use super::effects::{Effect, EffectName};
use crate::settings_error::SettingsError;

/// `[lo, hi]` per parameter, per effect. Unknown effects are rejected when parsing; unknown
/// fields, reversed or non-finite ranges, ranges that leave out the parameter's value and
/// bounds the effect itself would refuse by [`check`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Uncertainty(pub BTreeMap<EffectName, BTreeMap<String, [f64; 2]>>);

impl Uncertainty {
    /// No range at all (the section is then not written).
    pub fn is_empty(&self) -> bool {
        self.0.values().all(BTreeMap::is_empty)
    }

    /// The range of `effect.field`, if one is given.
    pub fn get(&self, effect: EffectName, field: &str) -> Option<[f64; 2]> {
        self.0.get(&effect)?.get(field).copied()
    }

    /// Sets the range of `effect.field`.
    pub fn insert(&mut self, effect: EffectName, field: &str, range: [f64; 2]) {
        self.0
            .entry(effect)
            .or_default()
            .insert(field.to_string(), range);
    }
}

impl super::TwinParams {
    /// These parameters with each one that has an `uncertainty` range set to `draw(range)`
    /// (domain randomization over what the identification could not pin down; `draw` should
    /// return a value in the range). The ranges themselves are kept. Without ranges, `draw` is
    /// never called and the twin is this one.
    ///
    /// Discovered `residual_terms` carry their own intervals (`ci95` per term, not a field of
    /// the effect's sub-map): each term in use with one is drawn within it too. When a term
    /// reads the clock, the clock starts at a time drawn within the recorded span: a drawn
    /// twin is the robot at any moment it was recorded at (a battery at any charge it was seen
    /// at), not only as it was last.
    pub fn drawn_within_uncertainty(&self, mut draw: impl FnMut([f64; 2]) -> f64) -> Self {
        let mut out = if self.uncertainty.is_empty() {
            self.clone()
        } else {
            let drawn = serde_json::to_value(self).ok().and_then(|mut doc| {
                for (name, ranges) in &self.uncertainty.0 {
                    for (field, &range) in ranges {
                        if let Some(slot) =
                            doc.get_mut(name.as_str()).and_then(|e| e.get_mut(field))
                        {
                            *slot = serde_json::Value::from(draw(range));
                        }
                    }
                }
                serde_json::from_value(doc).ok()
            });
            drawn.unwrap_or_else(|| self.clone())
        };
        if out.effects.contains(&EffectName::ResidualTerms) {
            for t in &mut out.residual_terms.terms {
                if let Some(range) = t.ci95 {
                    t.coefficient = draw(range).clamp(range[0], range[1]);
                }
            }
            let rt = &mut out.residual_terms;
            if rt.terms.iter().any(|t| t.feature.reads_clock()) {
                let span = rt.time_span_s;
                rt.start_clock_at(draw([0.0, span]).clamp(0.0, span));
            }
        }
        out
    }
}

/// The parameters inside an effect serialised as JSON (the `Effect` enum is externally
/// tagged: `{"OmegaGain": {"gain": 0.7}}`).
fn inner(
    tagged: &mut serde_json::Value,
) -> Option<&mut serde_json::Map<String, serde_json::Value>> {
    tagged.as_object_mut()?.values_mut().next()?.as_object_mut()
}

/// Checks `u` against the effects it names: `effect(name)` gives an effect's current
/// parameters, `dt_s` is the twin step their validation is against. A range must name a
/// numeric parameter of the effect, be finite with `lo ≤ hi`, contain the parameter's value,
/// and each bound must be a value the effect accepts (so every draw from it is a valid twin).
pub(super) fn check(
    u: &Uncertainty,
    effect: impl Fn(EffectName) -> Effect,
    dt_s: f64,
) -> Result<(), SettingsError> {
    for (name, ranges) in &u.0 {
        let mut tagged = serde_json::to_value(effect(*name)).unwrap_or_default();
        let current = inner(&mut tagged).cloned().unwrap_or_default();
        for (field, &[lo, hi]) in ranges {
            let key = format!("uncertainty.{}.{field}", name.as_str());
            let Some(value) = current.get(field).and_then(serde_json::Value::as_f64) else {
                let known: Vec<&str> = current
                    .iter()
                    .filter(|(_, v)| v.is_number())
                    .map(|(k, _)| k.as_str())
                    .collect();
                return Err(SettingsError::new(
                    key,
                    format!(
                        "`{}` has no numeric parameter `{field}` (it has: {})",
                        name.as_str(),
                        known.join(", ")
                    ),
                ));
            };
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(SettingsError::new(
                    key,
                    format!("must be [lo, hi], finite, lo <= hi; found [{lo}, {hi}]"),
                ));
            }
            if !(lo <= value && value <= hi) {
                return Err(SettingsError::new(
                    key,
                    format!(
                        "[{lo}, {hi}] does not contain {}.{field} = {value}",
                        name.as_str()
                    ),
                ));
            }
            for (which, bound) in [("lo", lo), ("hi", hi)] {
                let mut t = tagged.clone();
                if let Some(f) = inner(&mut t) {
                    f.insert(field.clone(), serde_json::Value::from(bound));
                }
                let at: Effect = serde_json::from_value(t).map_err(|err| {
                    SettingsError::new(key.clone(), format!("{which} bound {bound}: {err}"))
                })?;
                at.validate(dt_s).map_err(|err| {
                    SettingsError::new(
                        key.clone(),
                        format!("{which} bound {bound}: {}", err.reason),
                    )
                })?;
            }
        }
    }
    Ok(())
}
