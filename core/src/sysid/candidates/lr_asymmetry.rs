//! `lr_asymmetry`: unequal left/right wheel speeds, a yaw-rate offset ∝ v → twin `lr_asymmetry`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `ω* = ω_cmd + k·v_cmd`.
#[derive(Debug)]
pub struct LrAsymmetry;

impl Candidate for LrAsymmetry {
    fn name(&self) -> &'static str {
        "lr_asymmetry"
    }
    fn effect(&self) -> EffectName {
        EffectName::LrAsymmetry
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "omega_per_v_rad_m",
            bound: bound(-2.0, 2.0, 0.05),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.lr_asymmetry.omega_per_v_rad_m]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.lr_asymmetry.omega_per_v_rad_m = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.0]
    }
}
