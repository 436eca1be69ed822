//! Fitting the parameters of some effects, and evaluating a model on the validation set.
use crate::twin::{Effect, TwinParams};

use super::candidates::{self, Candidate};
use super::data::Dataset;
use super::lm::{self, Bound, LmResult};
use super::report::ErrorSummary;
use super::simulate::{pose_errors, residuals, Window, Windows};
use super::stats::count;

/// The effect chain of `p`, unchecked (the fit keeps every parameter inside its candidate's
/// box, which lies inside the effect's valid range).
pub fn effects_of(p: &TwinParams) -> Vec<Effect> {
    p.effects.iter().map(|n| p.effect(*n)).collect()
}

/// The candidates whose parameters `p`'s chain fits (its effects that have one).
pub fn free_of(p: &TwinParams) -> Vec<&'static dyn Candidate> {
    p.effects
        .iter()
        .filter_map(|e| candidates::for_effect(*e))
        .collect()
}

/// The values of `free`'s parameters in `p`, in order.
pub fn theta_of(p: &TwinParams, free: &[&'static dyn Candidate]) -> Vec<f64> {
    free.iter().flat_map(|c| c.get(p)).collect()
}

/// Per-channel residual RMS over `windows`, floored at `floor`.
pub fn channel_sigma(
    ds: &Dataset,
    p: &TwinParams,
    windows: &[Window],
    warmup: usize,
    floor: f64,
) -> [f64; 3] {
    let r = residuals(ds, &effects_of(p), windows, warmup);
    std::array::from_fn(|c| {
        let n = count(&r[c]).max(1) as f64;
        (r[c].iter().flatten().map(|x| x * x).sum::<f64>() / n)
            .sqrt()
            .max(floor)
    })
}

/// Fits the parameters of `free` (in that order, starting from their values in `p`) on the fit
/// windows, each channel weighted by `1/sigma`; returns the fitted parameters.
pub fn fit(
    ds: &Dataset,
    windows: &Windows,
    p: &TwinParams,
    free: &[&'static dyn Candidate],
    sigma: [f64; 3],
    iterations: usize,
) -> (TwinParams, LmResult) {
    let ones = vec![1.0; windows.fit.len()];
    fit_weighted(
        ds,
        &windows.fit,
        &ones,
        windows.warmup,
        p,
        free,
        sigma,
        iterations,
    )
}

/// As [`fit`] on `fit` windows, window `i` counted `weight[i]` times (its residuals scaled by
/// `√weight[i]`: a bootstrap resample without simulating a window twice).
#[allow(clippy::too_many_arguments)]
pub fn fit_weighted(
    ds: &Dataset,
    fit: &[Window],
    weight: &[f64],
    warmup: usize,
    p: &TwinParams,
    free: &[&'static dyn Candidate],
    sigma: [f64; 3],
    iterations: usize,
) -> (TwinParams, LmResult) {
    let theta0 = theta_of(p, free);
    let bounds: Vec<Bound> = free
        .iter()
        .flat_map(|c| c.params(p).into_iter().map(|q| q.bound))
        .collect();
    let with = |theta: &[f64]| {
        let mut q = p.clone();
        let mut i = 0;
        for c in free {
            let n = c.params(p).len();
            c.set(&mut q, &theta[i..i + n]);
            i += n;
        }
        q
    };
    let scale: Vec<f64> = weight.iter().map(|w| w.sqrt()).collect();
    let res = |theta: &[f64]| -> Vec<f64> {
        let r = residuals(ds, &effects_of(&with(theta)), fit, warmup);
        let mut out = Vec::new();
        for (c, segs) in r.iter().enumerate() {
            for (seg, k) in segs.iter().zip(&scale) {
                out.extend(seg.iter().map(|e| k * e / sigma[c]));
            }
        }
        out
    };
    let out = lm::minimize(res, &theta0, &bounds, iterations);
    (with(&out.theta), out)
}

/// A model's validation residuals and errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Residuals per channel (v, ω, v_y), per validation window.
    pub residuals: [Vec<Vec<f64>>; 3],
    /// Residual sum of squares per channel.
    pub rss: [f64; 3],
    /// Samples per channel.
    pub n: [usize; 3],
    /// The summary (v, ω RMSE; mean pose error at the horizon).
    pub summary: ErrorSummary,
}

impl Evaluation {
    /// Evaluates `p` on the validation windows.
    pub fn new(ds: &Dataset, windows: &Windows, p: &TwinParams) -> Self {
        let eff = effects_of(p);
        let residuals = residuals(ds, &eff, &windows.validation, windows.warmup);
        let rss: [f64; 3] =
            std::array::from_fn(|c| residuals[c].iter().flatten().map(|x| x * x).sum());
        let n: [usize; 3] = std::array::from_fn(|c| count(&residuals[c]));
        let pose = pose_errors(ds, &eff, &windows.horizon, windows.warmup);
        let rmse = |c: usize| (rss[c] / n[c].max(1) as f64).sqrt();
        let summary = ErrorSummary {
            v_rmse: rmse(0),
            w_rmse: rmse(1),
            pose_err: pose.iter().sum::<f64>() / pose.len().max(1) as f64,
        };
        Self {
            residuals,
            rss,
            n,
            summary,
        }
    }

    /// `−2 ln L = Σ_c N_c ln(max(RSS_c/N_c, floor²))`.
    pub fn neg2_log_lik(&self, floor: f64) -> f64 {
        (0..3)
            .map(|c| {
                let n = self.n[c] as f64;
                n * (self.rss[c] / n.max(1.0)).max(floor * floor).ln()
            })
            .sum()
    }

    /// All validation samples.
    pub fn samples(&self) -> usize {
        self.n.iter().sum()
    }
}
