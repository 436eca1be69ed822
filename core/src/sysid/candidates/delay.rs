//! `delay`: transport delay between the command and the motors → twin `transport_delay`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::fit::effects_of;
use crate::sysid::simulate::residuals;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `u*(t) = u(t − d)`. Evidence: residuals correlated with the command at positive lags.
#[derive(Debug)]
pub struct Delay;

impl Candidate for Delay {
    fn name(&self) -> &'static str {
        "delay"
    }
    fn effect(&self) -> EffectName {
        EffectName::TransportDelay
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![Param {
            name: "delay_s",
            bound: bound(0.0, 1.0, 0.1),
        }]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        vec![p.transport_delay.delay_s]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.transport_delay.delay_s = x[0];
    }
    /// The delay's cost has a local minimum per command step, so the start is the best of a
    /// coarse scan (0.02–0.6 s) by the unweighted velocity residual on the fit windows.
    fn initial(&self, p: &TwinParams, ds: &Dataset, windows: &Windows) -> Vec<f64> {
        let cost = |d: f64| {
            let mut q = p.clone();
            q.transport_delay.delay_s = d;
            let r = residuals(ds, &effects_of(&q), &windows.fit, windows.warmup);
            r[..2]
                .iter()
                .flatten()
                .flatten()
                .map(|e| e * e)
                .sum::<f64>()
        };
        let best = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6]
            .into_iter()
            .map(|d| (cost(d), d))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(0.1, |(_, d)| d);
        vec![best]
    }
}
