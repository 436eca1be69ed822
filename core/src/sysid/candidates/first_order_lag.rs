//! `first_order_lag`: actuator time constants → twin `first_order_lag`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v̇ = (v* − v)/τ_v`, `ω̇ = (ω* − ω)/τ_ω`.
#[derive(Debug)]
pub struct FirstOrderLag;

impl Candidate for FirstOrderLag {
    fn name(&self) -> &'static str {
        "first_order_lag"
    }
    fn effect(&self) -> EffectName {
        EffectName::FirstOrderLag
    }
    fn params(&self, p: &TwinParams) -> Vec<Param> {
        let dt_s = p.dt_s;
        vec![
            Param {
                name: "tau_v_s",
                bound: bound(0.5 * dt_s, 3.0, 0.1),
            },
            Param {
                name: "tau_omega_s",
                bound: bound(0.5 * dt_s, 3.0, 0.1),
            },
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.first_order_lag.tau_v_s, p.first_order_lag.tau_omega_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.first_order_lag.tau_v_s = x[0];
        p.first_order_lag.tau_omega_s = x[1];
    }
    fn initial(&self, _p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.1, 0.1]
    }
}
