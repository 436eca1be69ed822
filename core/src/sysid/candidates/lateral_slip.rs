//! `lateral_slip`: sideways skid in turns, `v_y ∝ v·ω` → twin `lateral_slip`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v_y = k·v·ω`.
#[derive(Debug)]
pub struct LateralSlip;

impl Candidate for LateralSlip {
    fn name(&self) -> &'static str {
        "lateral_slip"
    }
    fn effect(&self) -> EffectName {
        EffectName::LateralSlip
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "k_s",
            bound: bound(-1.0, 1.0, 0.05),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.lateral_slip.k_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.lateral_slip.k_s = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.0]
    }
}
