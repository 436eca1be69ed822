//! `wheel_slip`: the body moves a fixed fraction of the wheels' forward speed → twin
//! `wheel_slip` (its forward efficiency; the yaw efficiency is the yaw gain's to fit, the two
//! being the same steady state).
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v_x = η_v·v` on the body velocity odometry measures, the velocity state unchanged.
#[derive(Debug)]
pub struct WheelSlip;

impl Candidate for WheelSlip {
    fn name(&self) -> &'static str {
        "wheel_slip"
    }
    fn effect(&self) -> EffectName {
        EffectName::WheelSlip
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "v_efficiency",
            bound: bound(0.3, 1.5, 0.05),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.wheel_slip.v_efficiency]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.wheel_slip.v_efficiency = x[0];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![1.0]
    }
    fn describe(&self, p: &TwinParams) -> Option<String> {
        Some(format!(
            "the body moves at {:.1} % of the commanded forward speed (slip, or a wheel radius \
             or motor gain off)",
            100.0 * p.wheel_slip.v_efficiency
        ))
    }
}
