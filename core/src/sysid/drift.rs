//! Drift: does a parameter change over the recording (a battery sagging, a ground getting
//! wetter), where one fit would report its average?
//!
//! The recording's time is cut into `drift_windows` equal spans (by the time since each
//! recording's start). The final chain is refitted on the fit windows that start in each span
//! alone (Levenberg–Marquardt from the whole recording's estimate, the same channel weights),
//! with a block-bootstrap interval over those windows ([`uncertainty`](super::uncertainty),
//! `bootstrap_resamples` resamples, at least 10); a span with fewer than
//! [`MIN_SPAN_WINDOWS`] fit windows is left out (with 10 s blocks, every third held out, and
//! 4 s windows, a span of 40 s has 4 to 7: a 2-minute recording gives two spans; with 4, flat
//! MuJoCo ground showed lateral slip and a yaw acceleration limit "drifting"), and fewer than two spans is no analysis. A parameter **drifts** when two spans'
//! 95 % intervals do not overlap; its trend is the least-squares slope of the spans' values
//! against their mid times, `b = Σ(t−t̄)(x−x̄)/Σ(t−t̄)²`, reported per minute and as the change
//! from the first span to the last.
//!
//! Each span's twin is also judged where it was not fitted: on the validation starts that fall
//! in its span, the mean position error at the horizon with the span's twin against the whole
//! recording's twin on the same starts ([`PiecewiseError`]). That is what `--per-window`'s
//! twins are worth over the one average: on a drifting robot the average is wrong at both ends.
use serde::Serialize;

use crate::twin::TwinParams;

use super::data::Dataset;
use super::error::SysidError;
use super::fit::{channel_sigma, effects_of, fit_weighted, free_of};
use super::per_recording::spanning;
use super::search::{intervals_into_terms, param_label};
use super::settings::SysidSettings;
use super::simulate::{pose_errors, Window, Windows};
use super::uncertainty::{bootstrap, Estimate};

/// Fewest fit windows a span needs to be fitted alone (a bootstrap over fewer has too few
/// distinct resamples for its interval to mean much).
pub const MIN_SPAN_WINDOWS: usize = 5;

/// One span's fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpanFit {
    /// `[start, end)`, s since the recording's start.
    pub t_s: [f64; 2],
    /// Fit windows in it.
    pub windows: usize,
    /// `candidate.param` (`yaw_gain.gain`) → value and interval.
    pub params: std::collections::BTreeMap<String, Estimate>,
    /// The chain refitted on this span alone, with its own intervals (what `--per-window`
    /// writes).
    #[serde(skip)]
    pub twin: TwinParams,
    /// Validation starts (pose-error horizons) in this span.
    pub validation_starts: usize,
    /// Mean position error at the horizon from those starts, m: with the whole recording's
    /// twin, and with this span's (`None`: no start in the span).
    pub pose_err_whole_own: Option<[f64; 2]>,
}

/// The spans' twins on the validation starts of their own spans, against the whole
/// recording's twin on the same starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PiecewiseError {
    /// Validation starts in the fitted spans.
    pub starts: usize,
    /// Mean position error at the horizon with the whole recording's twin, m.
    pub whole_pose_err: f64,
    /// The same with each start's span twin, m.
    pub span_pose_err: f64,
}

/// A parameter whose spans disagree.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Drift {
    /// `candidate.param`.
    pub name: String,
    /// Value per span, in time order.
    pub values: Vec<f64>,
    /// Least-squares slope over time, per minute.
    pub trend_per_min: f64,
    /// Last span's value minus the first's.
    pub change: f64,
    /// One line for people.
    pub text: String,
}

/// The windowed fits and what drifts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Windowed {
    /// Each span's fit.
    pub spans: Vec<SpanFit>,
    /// The parameters whose spans' intervals do not all overlap.
    pub drift: Vec<Drift>,
    /// The spans' twins against the whole recording's on held-out starts (`None`: no span has
    /// a validation start).
    pub piecewise: Option<PiecewiseError>,
}

/// Fits `p`'s chain per span (module docs); `None` when fewer than two spans have enough fit
/// windows, or nothing is fitted.
pub fn windowed(
    ds: &Dataset,
    windows: &Windows,
    p: &TwinParams,
    s: &SysidSettings,
) -> Result<Option<Windowed>, SysidError> {
    let free = free_of(p);
    if s.drift_windows < 2 || free.is_empty() {
        return Ok(None);
    }
    let t_end = ds.t_s.iter().copied().fold(0.0, f64::max);
    let span_s = t_end / s.drift_windows as f64;
    if span_s <= 0.0 {
        return Ok(None);
    }
    let sigma = channel_sigma(ds, p, &windows.fit, windows.warmup, s.sigma_floor);
    let boot = SysidSettings {
        bootstrap_resamples: s.bootstrap_resamples.max(10),
        ..s.clone()
    };
    let mut spans = vec![];
    for i in 0..s.drift_windows {
        let (a, b) = (i as f64 * span_s, (i + 1) as f64 * span_s);
        let fit: Vec<_> = (windows.fit.iter().copied())
            .filter(|w| (a..b).contains(&ds.t_s[w.start]))
            .collect();
        if fit.len() < MIN_SPAN_WINDOWS {
            continue;
        }
        let ones = vec![1.0; fit.len()];
        let (q, _) = fit_weighted(
            ds,
            &fit,
            &ones,
            windows.warmup,
            p,
            &free,
            sigma,
            s.max_iterations,
        );
        let span_windows = Windows {
            fit: fit.clone(),
            ..windows.clone()
        };
        let mut q = q;
        let est = bootstrap(ds, &span_windows, &q, &boot, None)?;
        // The span's twin carries its own intervals, not the whole recording's (which need not
        // hold its values).
        q.uncertainty = spanning(&est, &[]);
        intervals_into_terms(&mut q, &est);
        spans.push(SpanFit {
            t_s: [a, b],
            windows: fit.len(),
            params: est
                .iter()
                .map(|e| {
                    (
                        format!("{}.{}", e.candidate, param_label(&q, e)),
                        e.estimate,
                    )
                })
                .collect(),
            validation_starts: 0,
            pose_err_whole_own: None,
            twin: q,
        });
    }
    if spans.len() < 2 {
        return Ok(None);
    }
    let piecewise = piecewise_error(ds, windows, p, &mut spans);
    let mut drift = vec![];
    for name in spans[0].params.keys() {
        let per: Vec<(f64, Estimate)> = spans
            .iter()
            .filter_map(|sp| Some((0.5 * (sp.t_s[0] + sp.t_s[1]), *sp.params.get(name)?)))
            .collect();
        // A span whose interval has no width did not determine the parameter (a limit the
        // span's data never reaches stays at its start): no evidence either way.
        let determined = per
            .iter()
            .all(|(_, e)| e.ci95.is_some_and(|[lo, hi]| hi > lo));
        let disjoint = per.iter().any(|(_, x)| {
            per.iter().any(|(_, y)| match (x.ci95, y.ci95) {
                (Some([_, xh]), Some([yl, _])) => xh < yl,
                _ => false,
            })
        });
        if !determined {
            continue;
        }
        if !disjoint || per.len() < 2 {
            continue;
        }
        let n = per.len() as f64;
        let tm = per.iter().map(|(t, _)| t).sum::<f64>() / n;
        let xm = per.iter().map(|(_, e)| e.value).sum::<f64>() / n;
        let stt: f64 = per.iter().map(|(t, _)| (t - tm).powi(2)).sum();
        let stx: f64 = per.iter().map(|(t, e)| (t - tm) * (e.value - xm)).sum();
        let slope_per_min = if stt > 0.0 { 60.0 * stx / stt } else { 0.0 };
        let values: Vec<f64> = per.iter().map(|(_, e)| e.value).collect();
        let change = values[values.len() - 1] - values[0];
        drift.push(Drift {
            text: format!(
                "{name} drifts: {} over {} spans of {span_s:.0} s (95 % intervals disjoint), \
                 trend {slope_per_min:+.4}/min, {change:+.4} first to last{}",
                values
                    .iter()
                    .map(|v| format!("{v:.4}"))
                    .collect::<Vec<_>>()
                    .join(" → "),
                per.len(),
                if xm != 0.0 {
                    format!(" ({:+.0} %)", 100.0 * change / values[0].abs().max(1e-12))
                } else {
                    String::new()
                }
            ),
            name: name.clone(),
            values,
            trend_per_min: slope_per_min,
            change,
        });
    }
    Ok(Some(Windowed {
        spans,
        drift,
        piecewise,
    }))
}

/// The windows of `w` that start in `[a, b)` s.
fn in_span(w: &[Window], ds: &Dataset, a: f64, b: f64) -> Vec<Window> {
    w.iter()
        .copied()
        .filter(|w| (a..b).contains(&ds.t_s[w.start]))
        .collect()
}

/// [`PiecewiseError`] over the fitted spans, each span's share written into it.
fn piecewise_error(
    ds: &Dataset,
    windows: &Windows,
    whole: &TwinParams,
    spans: &mut [SpanFit],
) -> Option<PiecewiseError> {
    let whole_effects = effects_of(whole);
    let (mut n, mut whole_sum, mut own_sum) = (0, 0.0, 0.0);
    for sp in spans {
        let starts = in_span(&windows.horizon, ds, sp.t_s[0], sp.t_s[1]);
        let w: f64 = pose_errors(ds, &whole_effects, &starts, windows.warmup)
            .iter()
            .sum();
        let o: f64 = pose_errors(ds, &effects_of(&sp.twin), &starts, windows.warmup)
            .iter()
            .sum();
        sp.validation_starts = starts.len();
        if !starts.is_empty() {
            let k = starts.len() as f64;
            sp.pose_err_whole_own = Some([w / k, o / k]);
        }
        (n, whole_sum, own_sum) = (n + starts.len(), whole_sum + w, own_sum + o);
    }
    (n > 0).then(|| PiecewiseError {
        starts: n,
        whole_pose_err: whole_sum / n as f64,
        span_pose_err: own_sum / n as f64,
    })
}
