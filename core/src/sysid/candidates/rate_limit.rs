//! `rate_limit`: bounded acceleration → twin `acceleration_limit`.
use super::{bound, quantile, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `|v̇| ≤ a_max`, `|ω̇| ≤ α_max`. Started at the 98th percentile of the measured rates over
/// 0.2 s: a limit above all the data has no gradient.
#[derive(Debug)]
pub struct RateLimit;

impl Candidate for RateLimit {
    fn name(&self) -> &'static str {
        "rate_limit"
    }
    fn effect(&self) -> EffectName {
        EffectName::AccelerationLimit
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![
            Param {
                name: "a_max_m_s2",
                bound: bound(0.05, 50.0, 0.2),
            },
            Param {
                name: "alpha_max_rad_s2",
                bound: bound(0.05, 200.0, 0.5),
            },
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![
            p.acceleration_limit.a_max_m_s2,
            p.acceleration_limit.alpha_max_rad_s2,
        ]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.acceleration_limit.a_max_m_s2 = x[0];
        p.acceleration_limit.alpha_max_rad_s2 = x[1];
    }
    fn initial(&self, _p: &TwinParams, ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        let lag = ((0.2 / ds.sample_dt_s).round() as usize).max(1);
        let span = lag as f64 * ds.sample_dt_s;
        let rates = |f: fn(&crate::sysid::data::Measured) -> f64| {
            let r: Vec<f64> = (lag..ds.len())
                .filter(|&k| ds.contiguous(k - lag, k))
                .map(|k| ((f(&ds.meas[k]) - f(&ds.meas[k - lag])) / span).abs())
                .collect();
            quantile(r, 0.98)
        };
        vec![
            rates(|m| m.v_m_s).max(0.1),
            rates(|m| m.omega_rad_s).max(0.1),
        ]
    }
}
