//! `yaw_bias`: a constant pull to one side → twin `yaw_bias`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `ω* = ω_cmd + b`.
#[derive(Debug)]
pub struct YawBias;

impl Candidate for YawBias {
    fn name(&self) -> &'static str {
        "yaw_bias"
    }
    fn effect(&self) -> EffectName {
        EffectName::YawBias
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "bias_rad_s",
            bound: bound(-1.0, 1.0, 0.05),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.yaw_bias.bias_rad_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.yaw_bias.bias_rad_s = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.0]
    }
}
