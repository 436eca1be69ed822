//! Discovery beyond the candidate library: when the residual stays structured after the library
//! search, fit it by sparse regression on a library of terms and add what it selects to the twin
//! as one effect, `residual_terms`, if it pays on validation data.
//!
//! **The regression.** On the fit windows the current chain's open-loop residual
//! `e_c,t` (channel c ∈ {v, ω, v_y}) is regressed on the terms `f_j,t` a bag holds: the
//! measured forward speed v, yaw rate ω, their product v·ω, |v|, the direction of travel,
//! sin θ and cos θ of the measured heading, the recorded commands v_cmd and ω_cmd (not on v_y,
//! which acts in the twin's body stage where no command is seen), the time τ into the recording
//! and the commands times τ (a gain drifting while it was recorded), and a constant:
//! `e_c ≈ Σ_{j∈S_c} β_j f_j`. The support S is chosen by greedy forward selection
//! (orthogonal least squares) with the information criterion sysid ranks effects with: with
//! Gaussian residuals of unknown variance, adding term j to channel c changes
//! `N_c ln(RSS_c/N_c) + k·pen` by `N_c ln(RSS_c'/RSS_c) + pen` (pen = 2 for AIC, ln N_c for
//! BIC). At each step the term with the most negative change over all channels is added, while
//! that change is below `−min_delta_ic` and the term removes at least
//! `discovery_min_gain` of its channel's residual sum of squares (the residual of an
//! output-error fit is autocorrelated, so N overstates the evidence; this floor keeps
//! negligible terms out), up to `discovery_max_terms`. `RSS_S = eᵀe − g_Sᵀ G_SS⁻¹ g_S`, with the
//! Gram matrix `G = FᵀF` and `g = Fᵀe` formed once.
//!
//! **The twin.** The selected terms with their least-squares coefficients become the twin's
//! [`ResidualTerms`](crate::twin::effects::ResidualTerms): a v or ω term adds to the actuator
//! target (command stage, so after the lag it shifts the velocity by `β f`, the residual's
//! units), a v_y term to the lateral body velocity. The terms are then fitted as the library's
//! effects are — output error, Levenberg–Marquardt on the fit windows (their coefficients
//! first, then the whole chain) — and kept only if the validation criterion drops by more than
//! `min_delta_ic`, the same test a library effect passes.
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::twin::effects::{ResidualTerms, Term, TermChannel as Channel, TermFeature as Feature};
use crate::twin::{EffectName, TwinInput};

use super::candidates::{self, residual_terms::ResidualTermsCandidate, Candidate};
use super::data::Dataset;
use super::fit::{channel_sigma, effects_of, fit, free_of, Evaluation};
use super::search::{ic, n_params};
use super::settings::SysidSettings;
use super::simulate::{residuals, Window, Windows};
use crate::twin::TwinParams;

/// What the regression selected and what the validation test said, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Discovery {
    /// The selected terms (`v.sin_heading`, ...) with their least-squares coefficients on the
    /// fit residual.
    pub selected: Vec<(String, f64)>,
    /// The share of each channel's fit-residual sum of squares the selected terms remove.
    pub explained: Vec<(String, f64)>,
    /// Change of the validation criterion with the terms fitted (negative = better).
    pub delta_ic: f64,
    /// Whether the terms were kept (`delta_ic < −min_delta_ic`).
    pub kept: bool,
}

/// The value of `f` at grid sample `k` (measured state, the command held over the step
/// before it, the time into its recording).
fn feature_at(ds: &Dataset, k: usize, f: Feature) -> f64 {
    let m = &ds.meas[k];
    let u = ds.cmd[(k * ds.substeps).saturating_sub(1)];
    f.value(
        m.v_m_s,
        m.omega_rad_s,
        m.theta_rad,
        &TwinInput::new(u.v_m_s, u.omega_rad_s),
        ds.t_s[k],
    )
}

/// The span the clock features are held within: the longest recording's.
fn time_span(ds: &Dataset) -> f64 {
    ds.t_s.iter().copied().fold(0.0, f64::max)
}

/// The terms each channel may use.
fn allowed(c: Channel) -> Vec<Feature> {
    Feature::ALL
        .into_iter()
        .filter(|f| c != Channel::Vy || !f.reads_command())
        .collect()
}

/// One channel's regression problem: `eᵀe`, `g = Fᵀe`, `G = FᵀF`, N.
struct Normal {
    features: Vec<Feature>,
    ee: f64,
    g: DVector<f64>,
    gram: DMatrix<f64>,
    n: usize,
}

impl Normal {
    fn new(ds: &Dataset, windows: &[Window], e: &[Vec<f64>], features: Vec<Feature>) -> Self {
        let p = features.len();
        let mut gram = DMatrix::zeros(p, p);
        let mut g = DVector::zeros(p);
        let (mut ee, mut n) = (0.0, 0);
        let mut row = vec![0.0; p];
        for (w, seg) in windows.iter().zip(e) {
            for (i, r) in seg.iter().enumerate() {
                let k = w.start + i + 1;
                for (x, f) in row.iter_mut().zip(&features) {
                    *x = feature_at(ds, k, *f);
                }
                for a in 0..p {
                    g[a] += row[a] * r;
                    for b in 0..p {
                        gram[(a, b)] += row[a] * row[b];
                    }
                }
                ee += r * r;
                n += 1;
            }
        }
        Self {
            features,
            ee,
            g,
            gram,
            n,
        }
    }

    /// Coefficients and RSS of the least-squares fit on the features `sel` (indices), `None`
    /// when they are collinear.
    fn solve(&self, sel: &[usize]) -> Option<(Vec<f64>, f64)> {
        if sel.is_empty() {
            return Some((vec![], self.ee));
        }
        let gs = DMatrix::from_fn(sel.len(), sel.len(), |a, b| self.gram[(sel[a], sel[b])]);
        let rs = DVector::from_iterator(sel.len(), sel.iter().map(|&a| self.g[a]));
        // Collinear (a feature constant on these windows, or a copy of another): refuse rather
        // than hand LM a huge coefficient.
        let scale = (0..sel.len()).map(|a| gs[(a, a)]).fold(0.0, f64::max);
        let beta = gs.clone().cholesky()?.solve(&rs);
        let rss = self.ee - beta.dot(&rs);
        let min_pivot = gs.symmetric_eigenvalues().min();
        if min_pivot.is_nan()
            || min_pivot <= 1e-9 * scale.max(1e-300)
            || !beta.iter().all(|b| b.is_finite())
        {
            return None;
        }
        Some((beta.iter().copied().collect(), rss.max(0.0)))
    }
}

/// Greedy forward selection (module docs) on the residual of `params` over the fit windows:
/// the selected terms with their coefficients, and each channel's explained share.
pub fn select_terms(
    ds: &Dataset,
    windows: &Windows,
    params: &TwinParams,
    s: &SysidSettings,
) -> (Vec<Term>, Vec<(String, f64)>) {
    let r = residuals(ds, &effects_of(params), &windows.fit, windows.warmup);
    let existing = &params.residual_terms.terms;
    let normal: Vec<Normal> = Channel::ALL
        .iter()
        .zip(&r)
        .map(|(c, e)| {
            let fs = allowed(*c)
                .into_iter()
                .filter(|f| !existing.iter().any(|t| t.channel == *c && t.feature == *f))
                .collect();
            Normal::new(ds, &windows.fit, e, fs)
        })
        .collect();
    let mut sel: Vec<Vec<usize>> = vec![vec![]; 3];
    let mut rss: Vec<f64> = normal.iter().map(|n| n.ee).collect();
    let max_terms = s
        .discovery_max_terms
        .min(crate::twin::effects::MAX_TERMS - existing.len());
    while sel.iter().map(Vec::len).sum::<usize>() < max_terms {
        let mut best: Option<(f64, usize, usize, f64)> = None;
        for (c, nm) in normal.iter().enumerate() {
            let nf = nm.n.max(2) as f64;
            let pen = match s.criterion {
                super::settings::Criterion::Aic => 2.0,
                super::settings::Criterion::Bic => nf.ln(),
            };
            for j in 0..nm.features.len() {
                if sel[c].contains(&j) || nm.n == 0 {
                    continue;
                }
                let mut trial = sel[c].clone();
                trial.push(j);
                let Some((_, new)) = nm.solve(&trial) else {
                    continue;
                };
                let floor = (s.sigma_floor * s.sigma_floor) * nf;
                let d = nf * (new.max(floor) / rss[c].max(floor)).ln() + pen;
                let gain = (rss[c] - new) / nm.ee.max(1e-300);
                if d < -s.min_delta_ic
                    && gain >= s.discovery_min_gain
                    && best.is_none_or(|b| d < b.0)
                {
                    best = Some((d, c, j, new));
                }
            }
        }
        let Some((_, c, j, new)) = best else { break };
        sel[c].push(j);
        rss[c] = new;
    }
    let mut terms = vec![];
    let mut explained = vec![];
    for (c, nm) in normal.iter().enumerate() {
        if sel[c].is_empty() {
            continue;
        }
        let Some((beta, rss_c)) = nm.solve(&sel[c]) else {
            continue;
        };
        explained.push((
            Channel::ALL[c].as_str().to_string(),
            1.0 - rss_c / nm.ee.max(1e-300),
        ));
        for (&j, b) in sel[c].iter().zip(beta) {
            terms.push(Term {
                channel: Channel::ALL[c],
                feature: nm.features[j],
                coefficient: b.clamp(-10.0, 10.0),
                ci95: None,
            });
        }
    }
    (terms, explained)
}

/// One discovery round on the chain `params` (validation evaluation `current`): the terms
/// selected, fitted and tested; the refitted chain with them when they are kept.
pub fn discover(
    ds: &Dataset,
    windows: &Windows,
    params: &TwinParams,
    current: &Evaluation,
    s: &SysidSettings,
) -> Option<(Discovery, Option<(TwinParams, f64)>)> {
    let (terms, explained) = select_terms(ds, windows, params, s);
    if terms.is_empty() {
        return None;
    }
    let floor = s.sigma_floor;
    let mut p = params.clone();
    if !p.effects.contains(&EffectName::ResidualTerms) {
        candidates::insert(&mut p.effects, EffectName::ResidualTerms);
    }
    let terms_all: Vec<Term> = (params.residual_terms.terms.iter().cloned())
        .chain(terms.iter().cloned())
        .collect();
    p.residual_terms = ResidualTerms {
        time_span_s: if terms_all.iter().any(|t| t.feature.reads_clock()) {
            time_span(ds)
        } else {
            0.0
        },
        terms: terms_all,
        clock_s: None,
    };
    let sigma = channel_sigma(ds, params, &windows.fit, windows.warmup, floor);
    let own: &'static dyn Candidate = &ResidualTermsCandidate;
    let (p, _) = fit(ds, windows, &p, &[own], sigma, s.screen_iterations);
    let e = Evaluation::new(ds, windows, &p);
    let d = ic(&e, n_params(&p), s.criterion, floor)
        - ic(current, n_params(params), s.criterion, floor);
    let kept = d < -s.min_delta_ic;
    let report = Discovery {
        selected: terms.iter().map(|t| (t.name(), t.coefficient)).collect(),
        explained,
        delta_ic: d,
        kept,
    };
    if !kept {
        return Some((report, None));
    }
    let sigma = channel_sigma(ds, &p, &windows.fit, windows.warmup, floor);
    let (p, _) = fit(ds, windows, &p, &free_of(&p), sigma, s.max_iterations);
    Some((report, Some((p, d))))
}
