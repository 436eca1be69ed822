//! `yaw_gain`: achieved over commanded yaw rate (skid) → twin `omega_gain`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `ω* = g·ω_cmd`.
#[derive(Debug)]
pub struct YawGain;

impl Candidate for YawGain {
    fn name(&self) -> &'static str {
        "yaw_gain"
    }
    fn effect(&self) -> EffectName {
        EffectName::OmegaGain
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "gain",
            bound: bound(0.05, 2.0, 0.1),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.omega_gain.gain]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.omega_gain.gain = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![1.0]
    }
}
