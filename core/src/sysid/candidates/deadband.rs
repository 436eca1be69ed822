//! `deadband`: small commands do not move the robot → twin `deadband`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `u* = sign(u)·max(|u| − d, 0)` on v and ω.
#[derive(Debug)]
pub struct Deadband;

impl Candidate for Deadband {
    fn name(&self) -> &'static str {
        "deadband"
    }
    fn effect(&self) -> EffectName {
        EffectName::Deadband
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![
            Param {
                name: "v_m_s",
                bound: bound(0.0, 1.0, 0.02),
            },
            Param {
                name: "omega_rad_s",
                bound: bound(0.0, 2.0, 0.05),
            },
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.deadband.v_m_s, p.deadband.omega_rad_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.deadband.v_m_s = x[0];
        p.deadband.omega_rad_s = x[1];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.01, 0.02]
    }
}
