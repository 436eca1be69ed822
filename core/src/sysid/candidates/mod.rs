//! The library of candidate effects, one file each. A candidate names an effect of the
//! documented vocabulary (`delay`, `first_order_lag`, `yaw_gain`, `yaw_bias`, `lr_asymmetry`,
//! `speed_slip`, `lateral_slip`, `saturation`, `rate_limit`, `deadband`, `world_force`,
//! `wheel_slip`), maps it to the twin effect that implements it, and exposes that effect's
//! parameters to the fit (get/set on [`TwinParams`], bounds, a starting guess from the data).
//! Every twin effect has one; `residual_terms` is not screened with the library: discovery
//! ([`super::discover`]) builds its terms from the residual, and its candidate only fits their
//! coefficients.
use crate::twin::{EffectName, TwinParams};

use super::data::Dataset;
use super::lm::Bound;
use super::simulate::Windows;

mod deadband;
mod delay;
mod first_order_lag;
mod lateral_slip;
mod lr_asymmetry;
mod rate_limit;
pub mod residual_terms;
mod saturation;
mod speed_slip;
mod wheel_slip;
mod world_force;
mod yaw_bias;
mod yaw_gain;

/// One fitted parameter: its field name in the effect's sub-map and its box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// Field name in the twin effect's sub-map (e.g. `tau_v_s`).
    pub name: &'static str,
    /// Bounds and scale.
    pub bound: Bound,
}

/// A candidate effect.
pub trait Candidate: Sync + std::fmt::Debug {
    /// Its name in the report vocabulary.
    fn name(&self) -> &'static str;
    /// The twin effect it adds.
    fn effect(&self) -> EffectName;
    /// Its parameters in `p` (their bounds may depend on the twin step `p.dt_s`; the
    /// discovered terms' count on `p`'s terms).
    fn params(&self, p: &TwinParams) -> Vec<Param>;
    /// Reads them from `p`.
    fn get(&self, p: &TwinParams) -> Vec<f64>;
    /// Writes them into `p`.
    fn set(&self, p: &mut TwinParams, x: &[f64]);
    /// Starting guess when the effect is added to `p` (default: the current values in `p`).
    fn initial(&self, p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        self.get(p)
    }
    /// Signals of the diagnosis ([`super::diagnose::SIGNALS`]) the validation residual must be
    /// correlated with before this candidate is screened (default none: always screened). An
    /// effect fixed in the world is only looked for where the residual follows the heading:
    /// with four free parameters it otherwise fits chance heading structure on flat ground.
    fn evidence(&self) -> &'static [&'static str] {
        &[]
    }
    /// What the fitted effect in `p` likely is, in words (default: nothing to add).
    fn describe(&self, _p: &TwinParams) -> Option<String> {
        None
    }
}

/// Every candidate, in the vocabulary's order.
pub fn library() -> [&'static dyn Candidate; 12] {
    [
        &delay::Delay,
        &first_order_lag::FirstOrderLag,
        &yaw_gain::YawGain,
        &yaw_bias::YawBias,
        &lr_asymmetry::LrAsymmetry,
        &speed_slip::SpeedSlip,
        &lateral_slip::LateralSlip,
        &saturation::Saturation,
        &rate_limit::RateLimit,
        &deadband::Deadband,
        &world_force::WorldForce,
        &wheel_slip::WheelSlip,
    ]
}

/// The candidate of a twin effect (every effect has one).
pub fn for_effect(e: EffectName) -> Option<&'static dyn Candidate> {
    let discovered: &'static dyn Candidate = &residual_terms::ResidualTermsCandidate;
    library()
        .into_iter()
        .chain(std::iter::once(discovered))
        .find(|c| c.effect() == e)
}

/// The candidate called `name`.
pub fn by_name(name: &str) -> Option<&'static dyn Candidate> {
    let discovered: &'static dyn Candidate = &residual_terms::ResidualTermsCandidate;
    library()
        .into_iter()
        .chain(std::iter::once(discovered))
        .find(|c| c.name() == name)
}

/// Where effects go in a chain built by sysid (the stage order of the twin: command-stage
/// effects from the wire to the motor, then rate, then body).
const CHAIN_ORDER: [EffectName; 13] = [
    EffectName::TransportDelay,
    EffectName::Deadband,
    EffectName::OmegaGain,
    EffectName::YawBias,
    EffectName::LrAsymmetry,
    EffectName::SpeedSlip,
    EffectName::VelocityLimit,
    EffectName::ResidualTerms,
    EffectName::FirstOrderLag,
    EffectName::AccelerationLimit,
    EffectName::LateralSlip,
    EffectName::WheelSlip,
    EffectName::ExternalForce,
];

/// Inserts `e` into `effects` before the first effect that comes later in the stage order.
pub fn insert(effects: &mut Vec<EffectName>, e: EffectName) {
    let rank = |x: EffectName| {
        CHAIN_ORDER
            .iter()
            .position(|y| *y == x)
            .unwrap_or(CHAIN_ORDER.len())
    };
    let at = effects
        .iter()
        .position(|x| rank(*x) > rank(e))
        .unwrap_or(effects.len());
    effects.insert(at, e);
}

/// `q`-quantile (0..1) of `x` (NaN-free), 0 for an empty slice.
pub(crate) fn quantile(mut x: Vec<f64>, q: f64) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    x.sort_by(f64::total_cmp);
    let i = ((x.len() - 1) as f64 * q).round() as usize;
    x[i.min(x.len() - 1)]
}

pub(crate) const fn bound(lo: f64, hi: f64, scale: f64) -> Bound {
    Bound { lo, hi, scale }
}
