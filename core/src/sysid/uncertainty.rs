//! How sure the fit is: a 95 % interval per identified parameter.
//!
//! **Block bootstrap.** The fit windows are the blocks: each is an independent open-loop run
//! from a measured state, and samples inside one are correlated (the residual of an output-error
//! fit is), so resampling samples would understate the spread. A resample draws as many windows
//! as there are, uniformly with replacement; the chain's parameters are refitted on it (window
//! `i` drawn `c_i` times weighs `c_i`, so no window is simulated twice) by Levenberg–Marquardt
//! from the estimate, with the channel weights of the estimate. The interval is the 2.5 and
//! 97.5 % percentiles of the `bootstrap_resamples` refits. Resampling is seeded
//! (`bootstrap_seed`), so a run is reproducible.
//!
//! A Gauss–Newton covariance `(JᵀJ)⁻¹σ²` would be cheaper, but it assumes independent samples
//! and a locally linear model; the bootstrap assumes neither, respects the parameters' bounds
//! (a lag near 0, a deadband at 0) and costs about half an identification at the default count.
//!
//! Recordings of differing systems (several terrains) each get their own intervals, and the
//! ranges spanning them all, in [`per_recording`](super::per_recording).
use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::twin::{EffectName, TwinParams};

use super::candidates::quantile;
use super::data::Dataset;
use super::error::SysidError;
use super::fit::{channel_sigma, fit_weighted, free_of, theta_of};
use super::settings::SysidSettings;
use super::simulate::Windows;

/// One parameter's estimate, as the report writes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The fitted value.
    pub value: f64,
    /// 95 % interval `[lo, hi]` (absent when `bootstrap_resamples` is 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ci95: Option<[f64; 2]>,
    /// How the interval was found: `block_bootstrap`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<&'static str>,
    /// Resamples behind it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resamples: Option<usize>,
}

/// One fitted parameter of the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamEstimate {
    /// Its candidate's name in the report (`yaw_gain`).
    pub candidate: &'static str,
    /// The twin effect holding it (`omega_gain`).
    pub effect: EffectName,
    /// Its field in the effect's sub-map (`gain`).
    pub param: &'static str,
    /// Value and interval.
    pub estimate: Estimate,
}

/// `candidate: {param: estimate}`, the report's layout.
pub type ByEffect = BTreeMap<String, BTreeMap<String, Estimate>>;

/// Groups estimates by candidate name.
pub fn by_effect(est: &[ParamEstimate]) -> ByEffect {
    let mut out = ByEffect::new();
    for e in est {
        out.entry(e.candidate.to_string())
            .or_default()
            .insert(e.param.to_string(), e.estimate);
    }
    out
}

/// The estimates of the parameters `p`'s chain fits, with block-bootstrap intervals over the
/// `windows.fit` windows when `s.bootstrap_resamples > 0` (module docs). `recording` names
/// the data in an error.
pub fn bootstrap(
    ds: &Dataset,
    windows: &Windows,
    p: &TwinParams,
    s: &SysidSettings,
    recording: Option<usize>,
) -> Result<Vec<ParamEstimate>, SysidError> {
    let free = free_of(p);
    let theta = theta_of(p, &free);
    let mut draws: Vec<Vec<f64>> = vec![Vec::with_capacity(s.bootstrap_resamples); theta.len()];
    let n = windows.fit.len();
    if s.bootstrap_resamples > 0 && !theta.is_empty() {
        if n < 2 {
            return Err(SysidError::TooFewBlocks {
                recording,
                windows: n,
                window_s: s.fit_window_s,
            });
        }
        let sigma = channel_sigma(ds, p, &windows.fit, windows.warmup, s.sigma_floor);
        let mut rng = Pcg64Mcg::seed_from_u64(s.bootstrap_seed);
        let mut count = vec![0usize; n];
        for _ in 0..s.bootstrap_resamples {
            count.fill(0);
            for _ in 0..n {
                count[rng.random_range(0..n)] += 1;
            }
            let (drawn, weight): (Vec<_>, Vec<f64>) = (0..n)
                .filter(|&i| count[i] > 0)
                .map(|i| (windows.fit[i], count[i] as f64))
                .unzip();
            let (q, _) = fit_weighted(
                ds,
                &drawn,
                &weight,
                windows.warmup,
                p,
                &free,
                sigma,
                s.bootstrap_iterations,
            );
            for (d, x) in draws.iter_mut().zip(theta_of(&q, &free)) {
                d.push(x);
            }
        }
    }
    let mut out = Vec::with_capacity(theta.len());
    let mut i = 0;
    for c in &free {
        for q in c.params(p) {
            let d = std::mem::take(&mut draws[i]);
            let ci95 = (!d.is_empty()).then(|| [quantile(d.clone(), 0.025), quantile(d, 0.975)]);
            out.push(ParamEstimate {
                candidate: c.name(),
                effect: c.effect(),
                param: q.name,
                estimate: Estimate {
                    value: theta[i],
                    ci95,
                    method: ci95.map(|_| "block_bootstrap"),
                    resamples: ci95.map(|_| s.bootstrap_resamples),
                },
            });
            i += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use rand_distr::{Distribution, Normal};

    use super::*;
    use crate::sysid::data::{CmdSample, OdomSample, Recording};
    use crate::sysid::fit::fit;
    use crate::twin::{Twin, TwinInput};

    /// A yaw gain and a lag, the skid-steer's two largest effects.
    fn truth() -> TwinParams {
        let mut p = TwinParams {
            effects: vec![EffectName::OmegaGain, EffectName::FirstOrderLag],
            ..TwinParams::default()
        };
        p.omega_gain.gain = 0.6;
        p.first_order_lag.tau_v_s = 0.3;
        p.first_order_lag.tau_omega_s = 0.15;
        p
    }

    /// Random piecewise-constant commands at 10 Hz through the twin, odometry at 50 Hz with
    /// noise of `noise` (v, m/s) and `3·noise` (ω, rad/s).
    fn record(p: &TwinParams, duration_s: f64, noise: f64, seed: u64) -> Recording {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let n01 = Normal::new(0.0, 1.0).expect("valid");
        let mut twin = Twin::new(p).expect("valid");
        let mut rec = Recording::default();
        let mut u = TwinInput::default();
        for k in 0..(duration_s / 0.02) as u64 {
            let t_ns = k * 20_000_000;
            if k % 5 == 0 {
                if k % 50 == 0 {
                    u = TwinInput::new(rng.random_range(-0.3..1.0), rng.random_range(-1.5..1.5));
                }
                rec.cmd.push(CmdSample {
                    t_ns,
                    v_m_s: u.v_m_s,
                    omega_rad_s: u.omega_rad_s,
                });
            }
            let st = twin.step(u, 0.02);
            let mut nz = |sd: f64| sd * n01.sample(&mut rng);
            rec.odom.push(OdomSample {
                t_ns: t_ns + 20_000_000,
                x_m: st.x_m,
                y_m: st.y_m,
                theta_rad: st.theta_rad,
                v_m_s: st.v_m_s + nz(noise),
                vy_m_s: nz(noise),
                omega_rad_s: st.omega_rad_s + nz(3.0 * noise),
            });
        }
        rec
    }

    /// Fits the truth's chain from a wrong start on `duration_s` of data recorded with `seed`;
    /// returns the estimates.
    fn estimates(duration_s: f64, seed: u64, s: &SysidSettings) -> Vec<ParamEstimate> {
        let rec = record(&truth(), duration_s, 0.03, seed);
        let ds = Dataset::build(&[rec], 0.02, s).expect("dataset");
        let windows = Windows::new(&ds, s);
        let mut start = truth();
        start.omega_gain.gain = 1.0;
        start.first_order_lag.tau_v_s = 0.1;
        start.first_order_lag.tau_omega_s = 0.1;
        let free = free_of(&start);
        let sigma = channel_sigma(&ds, &start, &windows.fit, windows.warmup, s.sigma_floor);
        let (p, _) = fit(&ds, &windows, &start, &free, sigma, s.max_iterations);
        bootstrap(&ds, &windows, &p, s, None).expect("enough windows")
    }

    /// Data from a known twin with noise. 60 s (8 fit windows) from six seeds: the 95 %
    /// intervals hold the true value at least 15 times in 18 (a bootstrap over 8 blocks runs
    /// a little narrow: 31 of 36 over twelve seeds when this was written); 240 s: every
    /// interval holds it, and each is narrower than three quarters of the mean 60 s width
    /// (about half, as 1/√N says).
    #[test]
    fn interval_holds_the_truth_and_shrinks_with_more_data() {
        let s = SysidSettings {
            bootstrap_resamples: 30,
            ..SysidSettings::default()
        };
        let t = truth();
        let want = [
            t.omega_gain.gain,
            t.first_order_lag.tau_v_s,
            t.first_order_lag.tau_omega_s,
        ];
        let holds = |e: &ParamEstimate, i: usize| {
            let [lo, hi] = e.estimate.ci95.expect("interval");
            lo <= want[i] && want[i] <= hi
        };
        let width = |e: &ParamEstimate| {
            let [lo, hi] = e.estimate.ci95.expect("interval");
            hi - lo
        };
        let mut held = 0;
        let mut mean_width = [0.0; 3];
        for seed in 1..=6 {
            let est = estimates(60.0, seed, &s);
            assert_eq!(est.len(), 3);
            for (i, e) in est.iter().enumerate() {
                held += usize::from(holds(e, i));
                mean_width[i] += width(e) / 6.0;
                eprintln!(
                    "60 s seed {seed}: {}.{} {:.4} {:.4?} (true {})",
                    e.effect.as_str(),
                    e.param,
                    e.estimate.value,
                    e.estimate.ci95.unwrap_or_default(),
                    want[i]
                );
            }
        }
        let long = estimates(240.0, 7, &s);
        for (i, e) in long.iter().enumerate() {
            eprintln!(
                "240 s: {}.{} {:.4} {:.4?} width {:.4}, mean 60 s width {:.4} (true {})",
                e.effect.as_str(),
                e.param,
                e.estimate.value,
                e.estimate.ci95.unwrap_or_default(),
                width(e),
                mean_width[i],
                want[i]
            );
            assert!(holds(e, i), "{e:?}");
            assert!(width(e) < 0.75 * mean_width[i], "{e:?}");
        }
        eprintln!("60 s: {held} of 18 intervals hold the true value");
        assert!(held >= 15, "{held} of 18");
        // Seeded: the same data gives the same intervals.
        assert_eq!(estimates(60.0, 1, &s), estimates(60.0, 1, &s));
    }
}
