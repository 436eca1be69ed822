//! `saturation`: a speed and yaw-rate envelope → twin `velocity_limit` (symmetric in v).
use super::{bound, quantile, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v ∈ [−v_max, v_max]`, `|ω| ≤ ω_max` on target and state. Started at the 99th percentile of
/// the measured speeds: a limit above all the data has no gradient.
#[derive(Debug)]
pub struct Saturation;

impl Candidate for Saturation {
    fn name(&self) -> &'static str {
        "saturation"
    }
    fn effect(&self) -> EffectName {
        EffectName::VelocityLimit
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![
            Param {
                name: "v_max_m_s",
                bound: bound(0.05, 5.0, 0.1),
            },
            Param {
                name: "omega_max_rad_s",
                bound: bound(0.05, 10.0, 0.1),
            },
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.velocity_limit.v_max_m_s, p.velocity_limit.omega_max_rad_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.velocity_limit.v_max_m_s = x[0];
        p.velocity_limit.v_min_m_s = -x[0];
        p.velocity_limit.omega_max_rad_s = x[1];
    }
    fn initial(&self, _p: &TwinParams, ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        let valid = || {
            ds.meas
                .iter()
                .zip(&ds.valid)
                .filter(|(_, v)| **v)
                .map(|(m, _)| m)
        };
        let v = quantile(valid().map(|m| m.v_m_s.abs()).collect(), 0.99);
        let w = quantile(valid().map(|m| m.omega_rad_s.abs()).collect(), 0.99);
        vec![v.max(0.06), w.max(0.06)]
    }
}
