//! Diagnosis of a validation residual: is it white, and what is it correlated with.
//!
//! Per channel: the mean (a constant offset, against ±3.29·σ/√N and ≥ `min_report_rho` of
//! the RMS), the autocorrelation at lags 1..`max_lag` against ±1.96/√N and Ljung–Box at level
//! `alpha`; cross-correlation at lags −`max_cross_lag`..=`max_cross_lag` with the signals the
//! twin could depend on: the commands `v_cmd`, `w_cmd`, their product `v_cmd*w_cmd`, `|v_cmd|`,
//! and the measured heading `heading_sin`, `heading_cos` (a slope or a disturbance fixed in the
//! world shows there). Structure is reported when |ρ| ≥ `min_report_rho` and outside the bound:
//! ±1.96/√N for the autocorrelation, ±3.29/√N (two-sided 0.1 %, as many lags and signals are
//! searched) for a cross-correlation.
use super::data::Dataset;
use super::report::Unexplained;
use super::settings::SysidSettings;
use super::simulate::{Window, CHANNELS};
use super::stats::{autocorrelation, count, cross_correlation_at, ljung_box};

/// Names of the signals tested.
pub const SIGNALS: [&str; 6] = [
    "v_cmd",
    "w_cmd",
    "v_cmd*w_cmd",
    "|v_cmd|",
    "heading_sin",
    "heading_cos",
];

fn signals(ds: &Dataset, windows: &[Window]) -> Vec<Vec<Vec<f64>>> {
    let ns = ds.substeps;
    (0..SIGNALS.len())
        .map(|s| {
            windows
                .iter()
                .map(|w| {
                    (w.start + 1..=w.start + w.len)
                        .map(|k| {
                            let u = ds.cmd[k * ns - 1];
                            let th = ds.meas[k].theta_rad;
                            match s {
                                0 => u.v_m_s,
                                1 => u.omega_rad_s,
                                2 => u.v_m_s * u.omega_rad_s,
                                3 => u.v_m_s.abs(),
                                4 => th.sin(),
                                _ => th.cos(),
                            }
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// The structure in `residuals` (`[channel][window][sample]` over `windows`).
pub fn diagnose(
    ds: &Dataset,
    windows: &[Window],
    residuals: &[Vec<Vec<f64>>; 3],
    s: &SysidSettings,
) -> Vec<Unexplained> {
    let sig = signals(ds, windows);
    let dt = ds.sample_dt_s;
    let mut out = vec![];
    for (c, r) in residuals.iter().enumerate() {
        let n = count(r);
        let var = r.iter().flatten().map(|x| x * x).sum::<f64>() / n.max(1) as f64;
        if n < 2 * s.max_lag || var.sqrt() < s.sigma_floor {
            continue;
        }
        let bound = 1.96 / (n as f64).sqrt();
        // A constant offset: autocorrelation removes the mean, so test it on its own.
        let mean = r.iter().flatten().sum::<f64>() / n as f64;
        let sd = (var - mean * mean).max(0.0).sqrt();
        if mean.abs() > 3.29 * sd / (n as f64).sqrt() && mean.abs() >= s.min_report_rho * var.sqrt()
        {
            out.push(Unexplained {
                channel: CHANNELS[c],
                kind: "mean",
                lags: vec![],
                lags_s: vec![],
                rho: mean / var.sqrt(),
                bound: 3.29 / (n as f64).sqrt(),
                ljung_box_q: None,
                p_value: None,
                signal: None,
                text: format!(
                    "{} residual has a mean of {mean:+.4} ({:.0} % of its RMS)",
                    CHANNELS[c],
                    100.0 * mean.abs() / var.sqrt()
                ),
            });
        }
        let rho = autocorrelation(r, s.max_lag);
        let (q, p) = ljung_box(&rho, n);
        if p < s.alpha {
            let lags: Vec<i64> = (1..=rho.len() as i64)
                .filter(|k| rho[*k as usize - 1].abs() > bound)
                .collect();
            let top = rho
                .iter()
                .copied()
                .max_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap_or(0.0);
            out.push(Unexplained {
                channel: CHANNELS[c],
                kind: "autocorrelation",
                lags_s: lags.iter().map(|k| *k as f64 * dt).collect(),
                text: format!(
                    "{} residual not white: Ljung-Box Q={q:.1} over {} lags, p={p:.2e}; |rho| > {bound:.3} at {} of {} lags (largest {top:+.2})",
                    CHANNELS[c],
                    rho.len(),
                    lags.len(),
                    rho.len()
                ),
                lags,
                rho: top,
                bound,
                ljung_box_q: Some(q),
                p_value: Some(p),
                signal: None,
            });
        }
        let l = s.max_cross_lag as i64;
        for (si, name) in SIGNALS.iter().enumerate() {
            let cc = cross_correlation_at(r, &sig[si], -l..=l);
            let Some((i, top)) = cc
                .iter()
                .copied()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            else {
                continue;
            };
            if top.abs() > 3.29 / (n as f64).sqrt() && top.abs() >= s.min_report_rho {
                let lag = i as i64 - l;
                out.push(Unexplained {
                    channel: CHANNELS[c],
                    kind: "cross_correlation",
                    lags: vec![lag],
                    lags_s: vec![lag as f64 * dt],
                    rho: top,
                    bound,
                    ljung_box_q: None,
                    p_value: None,
                    signal: Some(name),
                    text: format!(
                        "{} residual correlated with {name}: rho={top:+.2} at lag {lag} ({:+.2} s)",
                        CHANNELS[c],
                        lag as f64 * dt
                    ),
                });
            }
        }
    }
    out
}
