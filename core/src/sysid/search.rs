//! The loop: fit the declared effects, then add the best candidate by validation criterion,
//! refit, and repeat until the residual is white or nothing improves.
use std::collections::BTreeMap;

use crate::twin::{EffectName, TwinParams};

use super::candidates::{self, Candidate};
use super::data::{Dataset, Recording};
use super::diagnose::diagnose;
use super::discover::discover;
use super::drift::windowed;
use super::error::SysidError;
use super::fit::{channel_sigma, effects_of, fit, free_of, Evaluation};
use super::per_recording::spanning;
use super::report::{Effect, Evidence, Report};
use super::settings::{Criterion, SysidSettings};
use super::simulate::{pose_errors, Windows};
use super::uncertainty::{bootstrap, ParamEstimate};

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The report.
    pub report: Report,
    /// The calibrated twin parameters.
    pub params: TwinParams,
    /// The parameters given.
    pub initial: TwinParams,
    /// The aligned data.
    pub dataset: Dataset,
    /// Its fit and validation windows.
    pub windows: Windows,
    /// Every fitted parameter of the final chain, with its interval.
    pub estimates: Vec<ParamEstimate>,
}

pub(super) fn n_params(p: &TwinParams) -> usize {
    free_of(p).iter().map(|c| c.params(p).len()).sum()
}

pub(super) fn ic(e: &Evaluation, k: usize, criterion: Criterion, floor: f64) -> f64 {
    let pen = match criterion {
        Criterion::Aic => 2.0 * k as f64,
        Criterion::Bic => k as f64 * (e.samples().max(2) as f64).ln(),
    };
    e.neg2_log_lik(floor) + pen
}

/// The windows of `ds`, or which set has none.
pub(super) fn usable_windows(ds: &Dataset, s: &SysidSettings) -> Result<Windows, SysidError> {
    let windows = Windows::new(ds, s);
    if windows.fit.is_empty() {
        return Err(SysidError::NoWindows("fit"));
    }
    if windows.validation.is_empty() || windows.horizon.is_empty() {
        return Err(SysidError::NoWindows("validation"));
    }
    Ok(windows)
}

/// Identifies the twin from `recordings`, starting from `initial` (its effects are the declared
/// ones whose parameters are fitted; an empty chain is the ideal unicycle). The recordings are
/// pooled as one system (several bags of one robot on one ground); recordings of systems that
/// differ are for [`identify_per_recording`](super::identify_per_recording).
pub fn identify(
    recordings: &[Recording],
    initial: &TwinParams,
    s: &SysidSettings,
) -> Result<Outcome, SysidError> {
    initial.validate()?;
    let ds = Dataset::build(recordings, initial.dt_s, s)?;
    let windows = usable_windows(&ds, s)?;
    let floor = s.sigma_floor;
    let sigma = |p: &TwinParams| channel_sigma(&ds, p, &windows.fit, windows.warmup, floor);
    let mut params = initial.clone();
    if !free_of(&params).is_empty() {
        params = fit(
            &ds,
            &windows,
            &params,
            &free_of(&params),
            sigma(&params),
            s.max_iterations,
        )
        .0;
    }
    let mut current = Evaluation::new(&ds, &windows, &params);
    let mut found: Vec<Effect> = vec![];
    // Each step's choice and the runners-up within `tie_share` of it, revisited at the end.
    let mut ties: Vec<(&'static dyn Candidate, Vec<&'static dyn Candidate>)> = vec![];
    loop {
        let diagnosis = diagnose(&ds, &windows.validation, &current.residuals, s);
        if found.len() >= s.max_effects || diagnosis.is_empty() {
            break;
        }
        let evident = |c: &dyn Candidate| {
            c.evidence().is_empty()
                || diagnosis
                    .iter()
                    .any(|u| u.signal.is_some_and(|sig| c.evidence().contains(&sig)))
        };
        let sig = sigma(&params);
        let k0 = n_params(&params);
        let ic0 = ic(&current, k0, s.criterion, floor);
        let mut ranking = BTreeMap::new();
        let mut best: Option<(f64, &'static dyn Candidate, TwinParams)> = None;
        let mut screened: Vec<(f64, &'static dyn Candidate)> = vec![];
        for cand in candidates::library() {
            if params.effects.contains(&cand.effect()) || !evident(cand) {
                continue;
            }
            let mut p = params.clone();
            candidates::insert(&mut p.effects, cand.effect());
            let x0 = cand.initial(&p, &ds, &windows);
            cand.set(&mut p, &x0);
            let (p, _) = fit(&ds, &windows, &p, &[cand], sig, s.screen_iterations);
            let e = Evaluation::new(&ds, &windows, &p);
            let d = ic(&e, n_params(&p), s.criterion, floor) - ic0;
            ranking.insert(cand.name().to_string(), d);
            screened.push((d, cand));
            if best.as_ref().is_none_or(|b| d < b.0) {
                best = Some((d, cand, p));
            }
        }
        let Some((d, cand, p)) = best else { break };
        if d >= -s.min_delta_ic {
            break;
        }
        screened.sort_by(|a, b| a.0.total_cmp(&b.0));
        let runners_up: Vec<_> = (screened.iter())
            .filter(|(dj, cj)| {
                cj.name() != cand.name() && *dj < -s.min_delta_ic && *dj <= (1.0 - s.tie_share) * d
            })
            .map(|(_, cj)| *cj)
            .take(2)
            .collect();
        if !runners_up.is_empty() {
            ties.push((cand, runners_up));
        }
        let (p, _) = fit(&ds, &windows, &p, &free_of(&p), sigma(&p), s.max_iterations);
        let e = Evaluation::new(&ds, &windows, &p);
        let k = n_params(&p);
        let evidence = Evidence {
            criterion: criterion_name(s.criterion),
            delta_ic: d,
            delta_aic: ic(&e, k, Criterion::Aic, floor) - ic(&current, k0, Criterion::Aic, floor),
            delta_bic: ic(&e, k, Criterion::Bic, floor) - ic(&current, k0, Criterion::Bic, floor),
            error_before: current.summary,
            error_after: e.summary,
            ranking,
        };
        found.push(Effect {
            name: cand.name().to_string(),
            params: BTreeMap::new(),
            evidence,
            uncertainty: BTreeMap::new(),
            selected_by: vec![],
            says: None,
        });
        params = p;
        current = e;
    }
    revisit_ties(
        &ds,
        &windows,
        &ties,
        &mut params,
        &mut current,
        &mut found,
        s,
    );
    let mut discovery = None;
    // The drift analysis asks whether a time-invariant model's parameters move over the
    // recording; terms that read the clock are discovery's model of such a move and would take
    // it away from the spans, so with them the spans refit the library's chain.
    let library = params.clone();
    if s.discover && !diagnose(&ds, &windows.validation, &current.residuals, s).is_empty() {
        if let Some((d, kept)) = discover(&ds, &windows, &params, &current, s) {
            if let Some((p, delta_ic)) = kept {
                let e = Evaluation::new(&ds, &windows, &p);
                let k = n_params(&p);
                let k0 = n_params(&params);
                found.push(Effect {
                    name: "residual_terms".to_string(),
                    params: BTreeMap::new(),
                    evidence: Evidence {
                        criterion: criterion_name(s.criterion),
                        delta_ic,
                        delta_aic: ic(&e, k, Criterion::Aic, floor)
                            - ic(&current, k0, Criterion::Aic, floor),
                        delta_bic: ic(&e, k, Criterion::Bic, floor)
                            - ic(&current, k0, Criterion::Bic, floor),
                        error_before: current.summary,
                        error_after: e.summary,
                        ranking: BTreeMap::new(),
                    },
                    uncertainty: BTreeMap::new(),
                    selected_by: vec![],
                    says: None,
                });
                params = p;
            }
            discovery = Some(d);
        }
    }
    let clocked = (params.residual_terms.terms.iter()).any(|t| t.feature.reads_clock());
    let drift_chain = clocked.then_some(&library);
    let mut out = conclude(ds, windows, initial, params, found, s, drift_chain)?;
    out.report.discovery = discovery;
    Ok(out)
}

/// Each near-tie of the search revisited in turn ([`revisit`]), on the chain as the swaps
/// before it left it. A swap renames the step's effect in `found`; the step's evidence stays
/// (the ranking it was chosen from), with the runner-up's own screening change and the errors
/// of the swapped chain.
fn revisit_ties(
    ds: &Dataset,
    windows: &Windows,
    ties: &[(&'static dyn Candidate, Vec<&'static dyn Candidate>)],
    params: &mut TwinParams,
    current: &mut Evaluation,
    found: &mut [Effect],
    s: &SysidSettings,
) {
    for (chosen, runners_up) in ties {
        let Some((alt, q, e)) = revisit(ds, windows, params, current, *chosen, runners_up, s)
        else {
            continue;
        };
        for f in found.iter_mut().filter(|f| f.name == chosen.name()) {
            f.name = alt.name().to_string();
            if let Some(d) = f.evidence.ranking.get(alt.name()) {
                f.evidence.delta_ic = *d;
            }
            f.evidence.error_after = e.summary;
        }
        *params = q;
        *current = e;
    }
}

/// The multi-step output error of `p` on the fit data as a criterion: the position error
/// `Δp` after the horizon from each start in the fit blocks, taken as Gaussian in x and y,
/// `−2 ln L + k ln n = n ln(Σ‖Δp‖²/n) + k ln n` with n twice the starts.
pub(super) fn pose_ic(ds: &Dataset, windows: &Windows, p: &TwinParams) -> f64 {
    let e = pose_errors(ds, &effects_of(p), &windows.fit_horizon, windows.warmup);
    let n = 2.0 * e.len().max(1) as f64;
    let mse = e.iter().map(|x| x * x).sum::<f64>() / n;
    n * mse.max(1e-12).ln() + n_params(p) as f64 * n.ln()
}

/// A near-tie revisited with the whole chain in place: `chosen` (in `params`) replaced by each
/// of `runners_up` not in it, everything refitted together. A swap is taken when the pose's
/// multi-step output error on the fit data ([`pose_ic`]) prefers it by more than
/// `min_delta_ic` and the validation criterion, which chose `chosen`, does not rise by more
/// than `min_delta_ic`; of several, the one the pose prefers most.
///
/// Why: the forward search ranks a step's candidates with only the chain before it, so a tie
/// between, say, a lag and a rate limit is settled before a later effect (a slope's force and
/// its turn creep) takes part of what either explained; and it ranks them by velocity
/// residuals, while what the twin is for — the pose seconds ahead — integrates them.
fn revisit(
    ds: &Dataset,
    windows: &Windows,
    params: &TwinParams,
    current: &Evaluation,
    chosen: &'static dyn Candidate,
    runners_up: &[&'static dyn Candidate],
    s: &SysidSettings,
) -> Option<(&'static dyn Candidate, TwinParams, Evaluation)> {
    if !params.effects.contains(&chosen.effect()) {
        return None;
    }
    let floor = s.sigma_floor;
    let sigma = |p: &TwinParams| channel_sigma(ds, p, &windows.fit, windows.warmup, floor);
    let ic0 = ic(current, n_params(params), s.criterion, floor);
    let pose0 = pose_ic(ds, windows, params);
    let mut best: Option<(f64, &'static dyn Candidate, TwinParams, Evaluation)> = None;
    for &alt in runners_up {
        if params.effects.contains(&alt.effect()) {
            continue;
        }
        let mut q = params.clone();
        q.effects.retain(|e| *e != chosen.effect());
        candidates::insert(&mut q.effects, alt.effect());
        let x0 = alt.initial(&q, ds, windows);
        alt.set(&mut q, &x0);
        let (q, _) = fit(ds, windows, &q, &[alt], sigma(&q), s.screen_iterations);
        let (q, _) = fit(ds, windows, &q, &free_of(&q), sigma(&q), s.max_iterations);
        let e = Evaluation::new(ds, windows, &q);
        let d_ic = ic(&e, n_params(&q), s.criterion, floor) - ic0;
        let d_pose = pose_ic(ds, windows, &q) - pose0;
        if d_pose < -s.min_delta_ic
            && d_ic < s.min_delta_ic
            && best.as_ref().is_none_or(|b| d_pose < b.0)
        {
            best = Some((d_pose, alt, q, e));
        }
    }
    best.map(|(_, alt, q, e)| (alt, q, e))
}

fn criterion_name(c: Criterion) -> &'static str {
    match c {
        Criterion::Aic => "aic",
        Criterion::Bic => "bic",
    }
}

/// The outcome of the chain `params` fitted on `ds`: every fitted parameter's estimate and
/// interval (filled into the `found` effects it belongs to, and into `params.uncertainty`),
/// the validation errors of `initial` and `params`, and what the residual still shows. The
/// spans of the drift analysis refit `drift_chain` (default `params`).
pub(super) fn conclude(
    ds: Dataset,
    windows: Windows,
    initial: &TwinParams,
    mut params: TwinParams,
    mut found: Vec<Effect>,
    s: &SysidSettings,
    drift_chain: Option<&TwinParams>,
) -> Result<Outcome, SysidError> {
    let before = Evaluation::new(&ds, &windows, initial);
    let current = Evaluation::new(&ds, &windows, &params);
    let estimates = bootstrap(&ds, &windows, &params, s, None)?;
    params.uncertainty = spanning(&estimates, &[]);
    intervals_into_terms(&mut params, &estimates);
    for f in &mut found {
        for e in estimates.iter().filter(|e| e.candidate == f.name) {
            let name = param_label(&params, e);
            f.params.insert(name.clone(), e.estimate.value);
            if e.estimate.ci95.is_some() {
                f.uncertainty.insert(name, e.estimate);
            }
        }
        f.says = candidates::by_name(&f.name).and_then(|c| c.describe(&params));
    }
    let unexplained = diagnose(&ds, &windows.validation, &current.residuals, s);
    let windowed = windowed(&ds, &windows, drift_chain.unwrap_or(&params), s)?;
    let report = Report {
        effects: found,
        error_before: before.summary,
        error_after: current.summary,
        residual_white: unexplained.is_empty(),
        unexplained,
        per_bag: vec![],
        dropped: vec![],
        discovery: None,
        windowed,
    };
    Ok(Outcome {
        report,
        params,
        initial: initial.clone(),
        dataset: ds,
        windows,
        estimates,
    })
}

/// The report's name of a fitted parameter: its field, or for a discovered term its
/// `channel.feature` (`terms[0]` → `v.sin_heading`).
pub(super) fn param_label(p: &TwinParams, e: &ParamEstimate) -> String {
    if e.effect == EffectName::ResidualTerms {
        if let Some(t) = slot(e).and_then(|i| p.residual_terms.terms.get(i)) {
            return t.name();
        }
    }
    e.param.to_string()
}

/// Discovered terms carry their intervals in the twin file themselves (each term, its
/// coefficient, its interval), not in `uncertainty:` (whose entries name an effect's fields).
pub(super) fn intervals_into_terms(p: &mut TwinParams, est: &[ParamEstimate]) {
    for e in est.iter().filter(|e| e.effect == EffectName::ResidualTerms) {
        if let Some(t) = slot(e).and_then(|i| p.residual_terms.terms.get_mut(i)) {
            t.ci95 = e
                .estimate
                .ci95
                .map(|[lo, hi]| [lo.min(t.coefficient), hi.max(t.coefficient)]);
        }
    }
}

/// The term index of a `residual_terms` parameter (`terms[3]` → 3).
fn slot(e: &ParamEstimate) -> Option<usize> {
    e.param
        .strip_prefix("terms[")
        .and_then(|r| r.strip_suffix(']'))
        .and_then(|i| i.parse().ok())
}
