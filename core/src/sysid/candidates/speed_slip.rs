//! `speed_slip`: the achieved speed falls behind more the faster → twin `speed_slip`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v* = v_cmd·(1 − k·|v_cmd|)`.
#[derive(Debug)]
pub struct SpeedSlip;

impl Candidate for SpeedSlip {
    fn name(&self) -> &'static str {
        "speed_slip"
    }
    fn effect(&self) -> EffectName {
        EffectName::SpeedSlip
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "k_s_m",
            bound: bound(-1.0, 1.0, 0.05),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.speed_slip.k_s_m]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.speed_slip.k_s_m = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.0]
    }
}
