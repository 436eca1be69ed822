//! Recordings of systems that differ — one robot on several terrains — identified as one twin
//! whose randomization spans every one of them.
//!
//! **Why not one pooled search.** [`identify`] treats its recordings as one system: an effect
//! is kept when it lowers the criterion on all of them together. When they differ in a main
//! effect, the difference between them is structure that no single value of that effect
//! explains, and the search may keep whichever effect's shape best imitates the mixture
//! instead. On MuJoCo grass, asphalt and granular bags whose yaw gains are 0.14, 0.07 and 0.49
//! when each is identified alone, the pooled search keeps a 0.95 rad/s yaw deadband and no yaw
//! gain; refitting that chain per recording then only says where each terrain lies within the
//! wrong effects, and a policy trained on the span never meets a robot that turns at 7 %.
//!
//! **What [`identify_per_recording`] does instead.**
//! 1. *Selection per recording.* Each recording is identified alone (no intervals yet), so
//!    every terrain keeps the effects its own evidence selects.
//! 2. *The union chain:* the declared effects and every effect some recording selected, in
//!    the twin's stage order, refitted on each recording's own data from its own fit (an
//!    effect it did not select starts at the guess the search starts that effect from). On a
//!    recording that did not select an effect, the refit puts it where that recording says it
//!    is, usually near neutral — which the randomization must cover too.
//! 3. *Backward elimination across recordings.* The forward search is greedy: alone, a
//!    recording may imitate its main effect with others that fit its data nearly as well
//!    (a yaw gain of 0.07 with a yaw saturation at 0.07 rad/s and a deadband, when the
//!    saturation happened to score best before any lag was in the chain). In the union the
//!    true effect is there as well, so the imitation is redundant: an effect is dropped when,
//!    with every recording refitted without it, no recording's validation criterion rises by
//!    `min_delta_ic` (the forward search would not add it back on any of them), the least
//!    needed first, until each remaining effect is needed by some recording.
//! 4. *Each recording's values and intervals*: the pruned chain refitted on it, with a
//!    block-bootstrap interval over its own fit windows. The recordings' values are then values
//!    of the same parameters, comparable and ready to span.
//! 5. *The twin's values:* the pruned chain fitted to all recordings together, starting from
//!    the mean of their values: the one model that predicts every recording best, which is what
//!    a controller's prediction model takes and where the ranges are centred. The report's
//!    errors and unexplained structure are this fit's, on all the validation data.
//! 6. *The ranges* ([`spanning`]): per parameter, the smallest `[lo, hi]` that holds the joint
//!    value and interval and every recording's value and interval.
//!
//! Training draws each parameter uniformly within its range, independently of the others
//! (`TwinParams::drawn_within_uncertainty`), so the ranges form a box: it holds every terrain
//! measured, and also combinations none of them showed (one terrain's yaw gain with another's
//! lateral slip). That errs on the side of a policy that has met every terrain.
use crate::twin::{EffectName, TwinParams, Uncertainty};

use super::candidates;
use super::data::{Dataset, Recording};
use super::error::SysidError;
use super::fit::{channel_sigma, fit, free_of, Evaluation};
use super::report::{BagFit, Dropped, Effect, ErrorSummary};
use super::search::{conclude, ic, identify, n_params, usable_windows, Outcome};
use super::settings::SysidSettings;
use super::uncertainty::{bootstrap, by_effect, ParamEstimate};

/// One recording fitted alone.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingFit {
    /// Index of the recording in the input.
    pub recording: usize,
    /// The effects its own search selected, in the order it added them.
    pub selected: Vec<String>,
    /// The twin's chain refitted on this recording.
    pub params: TwinParams,
    /// Its parameters' estimates and intervals.
    pub estimates: Vec<ParamEstimate>,
    /// Validation errors on this recording of the model given.
    pub error_before: ErrorSummary,
    /// Validation errors on this recording of `params`.
    pub error_after: ErrorSummary,
}

impl RecordingFit {
    /// This fit as the report's `per_bag` entry, `bag` naming the recording.
    pub fn report(&self, bag: Option<String>) -> BagFit {
        BagFit {
            recording: self.recording,
            bag,
            selected: self.selected.clone(),
            effects: by_effect(&self.estimates),
            error_before: self.error_before,
            error_after: self.error_after,
        }
    }
}

/// What [`identify_per_recording`] found.
#[derive(Debug, Clone)]
pub struct PerRecording {
    /// The joint twin (its `uncertainty` the spanning ranges) and its report; the report's
    /// `per_bag` is left for the caller, who can name the recordings
    /// ([`RecordingFit::report`]).
    pub outcome: Outcome,
    /// Each recording with the twin's chain, in input order.
    pub recordings: Vec<RecordingFit>,
}

/// Identifies `recordings` of differing systems as one twin (module docs): each selects its
/// own effects, the union (less what no recording needs) is refitted on each and on all, and
/// the twin's `uncertainty` spans them. An error from one recording alone names it.
pub fn identify_per_recording(
    recordings: &[Recording],
    initial: &TwinParams,
    s: &SysidSettings,
) -> Result<PerRecording, SysidError> {
    initial.validate()?;
    // Built first: a recording without data is named by its index in the input.
    let ds = Dataset::build(recordings, initial.dt_s, s)?;
    let windows = usable_windows(&ds, s)?;
    // Discovery's terms differ from recording to recording (no one slot means one thing in
    // all), so the recordings select from the library only.
    let selecting = SysidSettings {
        bootstrap_resamples: 0,
        discover: false,
        ..s.clone()
    };
    let own: Vec<Outcome> = (recordings.iter().enumerate())
        .map(|(r, rec)| {
            identify(std::slice::from_ref(rec), initial, &selecting).map_err(|e| {
                SysidError::Recording {
                    recording: r,
                    error: Box::new(e),
                }
            })
        })
        .collect::<Result<_, _>>()?;
    let mut chain = initial.effects.clone();
    for e in own.iter().flat_map(|o| &o.params.effects) {
        if !chain.contains(e) {
            candidates::insert(&mut chain, *e);
        }
    }
    let mut each: Vec<TwinParams> = own
        .iter()
        .map(|o| refit(o, &start_of(o, &chain), s))
        .collect();
    let mut dropped = vec![];
    while let Some(d) = least_needed(&own, &each, initial, s) {
        chain.retain(|e| *e != d.effect);
        each = d.refits;
        dropped.push(Dropped {
            name: d.name.to_string(),
            delta_ic: d.rise,
            recording: d.recording,
        });
    }
    let fits = (own.iter().zip(each).enumerate())
        .map(|(r, (o, params))| {
            let (ds, windows) = (&o.dataset, &o.windows);
            Ok(RecordingFit {
                recording: r,
                selected: o.report.effects.iter().map(|e| e.name.clone()).collect(),
                error_before: Evaluation::new(ds, windows, initial).summary,
                error_after: Evaluation::new(ds, windows, &params).summary,
                estimates: bootstrap(ds, windows, &params, s, Some(r))?,
                params,
            })
        })
        .collect::<Result<Vec<_>, SysidError>>()?;
    let mut start = TwinParams {
        effects: chain,
        ..initial.clone()
    };
    for c in free_of(&start) {
        let mut mean = c.get(&start);
        mean.fill(0.0);
        for f in &fits {
            for (m, x) in mean.iter_mut().zip(c.get(&f.params)) {
                *m += x / fits.len() as f64;
            }
        }
        c.set(&mut start, &mean);
    }
    let sigma = channel_sigma(&ds, &start, &windows.fit, windows.warmup, s.sigma_floor);
    let free = free_of(&start);
    let (joint, _) = fit(&ds, &windows, &start, &free, sigma, s.max_iterations);
    let found = selected_effects(&joint, &own);
    let mut outcome = conclude(ds, windows, initial, joint, found, s, None)?;
    outcome.params.uncertainty = spanning(&outcome.estimates, &fits);
    outcome.report.dropped = dropped;
    Ok(PerRecording {
        outcome,
        recordings: fits,
    })
}

/// The start of recording `own`'s refit with `chain`: its own fit, and each effect of the
/// chain it did not select at the starting guess the search gives that effect.
fn start_of(own: &Outcome, chain: &[EffectName]) -> TwinParams {
    let mut start = TwinParams {
        effects: chain.to_vec(),
        ..own.params.clone()
    };
    for c in free_of(&start) {
        if !own.params.effects.contains(&c.effect()) {
            let x0 = c.initial(&start, &own.dataset, &own.windows);
            c.set(&mut start, &x0);
        }
    }
    start
}

/// `start`'s chain fitted on the fit windows of the recording identified as `own`.
fn refit(own: &Outcome, start: &TwinParams, s: &SysidSettings) -> TwinParams {
    let (ds, w) = (&own.dataset, &own.windows);
    let sigma = channel_sigma(ds, start, &w.fit, w.warmup, s.sigma_floor);
    fit(ds, w, start, &free_of(start), sigma, s.max_iterations).0
}

/// The validation criterion of `p` on the recording identified as `own`.
fn criterion(own: &Outcome, p: &TwinParams, s: &SysidSettings) -> f64 {
    let e = Evaluation::new(&own.dataset, &own.windows, p);
    ic(&e, n_params(p), s.criterion, s.sigma_floor)
}

/// An effect the chain can do without.
struct LeastNeeded {
    effect: EffectName,
    name: &'static str,
    /// The largest rise of the criterion on one recording without it.
    rise: f64,
    recording: usize,
    /// Each recording refitted without it.
    refits: Vec<TwinParams>,
}

/// Of the effects in `each`'s chain that were not declared in `initial`, the one whose
/// removal raises the validation criterion least on the recording that needs it most — if
/// no recording's criterion rises by `min_delta_ic` or more (the forward search would not
/// have added it back on any of them).
fn least_needed(
    own: &[Outcome],
    each: &[TwinParams],
    initial: &TwinParams,
    s: &SysidSettings,
) -> Option<LeastNeeded> {
    let first = each.first()?;
    let with: Vec<f64> = (own.iter().zip(each))
        .map(|(o, p)| criterion(o, p, s))
        .collect();
    let mut best: Option<LeastNeeded> = None;
    for c in free_of(first) {
        if initial.effects.contains(&c.effect()) {
            continue;
        }
        let refits: Vec<TwinParams> = (own.iter().zip(each))
            .map(|(o, p)| {
                let mut q = p.clone();
                q.effects.retain(|e| *e != c.effect());
                refit(o, &q, s)
            })
            .collect();
        let (recording, rise) = (own.iter().zip(&refits).zip(&with).enumerate())
            .map(|(r, ((o, q), w))| (r, criterion(o, q, s) - w))
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        if rise < s.min_delta_ic && best.as_ref().is_none_or(|b| rise < b.rise) {
            best = Some(LeastNeeded {
                effect: c.effect(),
                name: c.name(),
                rise,
                recording,
                refits,
            });
        }
    }
    best
}

/// The report's effects of the chain `joint`: each one some recording selected, with the
/// recordings that selected it, the one whose own search gained most by it first, and that
/// one's evidence.
fn selected_effects(joint: &TwinParams, own: &[Outcome]) -> Vec<Effect> {
    let mut out = vec![];
    for c in free_of(joint) {
        let mut by: Vec<(usize, &Effect)> = (own.iter().enumerate())
            .filter_map(|(r, o)| Some((r, o.report.effects.iter().find(|e| e.name == c.name())?)))
            .collect();
        by.sort_by(|a, b| a.1.evidence.delta_ic.total_cmp(&b.1.evidence.delta_ic));
        let Some((_, strongest)) = by.first() else {
            continue;
        };
        out.push(Effect {
            name: c.name().to_string(),
            params: Default::default(),
            evidence: strongest.evidence.clone(),
            uncertainty: Default::default(),
            selected_by: by.iter().map(|(r, _)| *r).collect(),
            says: None,
        });
    }
    out
}

/// Per parameter of `joint`, the smallest `[lo, hi]` holding its value and interval and every
/// `per_recording` fit's value and interval: the twin file's `uncertainty:` section (a
/// parameter with neither an interval nor per-recording fits gets no range).
pub fn spanning(joint: &[ParamEstimate], per_recording: &[RecordingFit]) -> Uncertainty {
    let mut u = Uncertainty::default();
    for j in joint {
        if (j.estimate.ci95.is_none() && per_recording.is_empty())
            || j.effect == EffectName::ResidualTerms
        {
            continue;
        }
        let others = per_recording
            .iter()
            .flat_map(|f| &f.estimates)
            .filter(|e| e.effect == j.effect && e.param == j.param);
        let (mut lo, mut hi) = (j.estimate.value, j.estimate.value);
        for e in std::iter::once(j).chain(others) {
            let [a, b] = e.estimate.ci95.unwrap_or([e.estimate.value; 2]);
            lo = lo.min(a).min(e.estimate.value);
            hi = hi.max(b).max(e.estimate.value);
        }
        u.insert(j.effect, j.param, [lo, hi]);
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sysid::uncertainty::Estimate;

    #[test]
    fn spanning_covers_the_joint_and_every_recording() {
        let est = |value: f64, lo: f64, hi: f64| ParamEstimate {
            candidate: "yaw_gain",
            effect: EffectName::OmegaGain,
            param: "gain",
            estimate: Estimate {
                value,
                ci95: Some([lo, hi]),
                method: Some("block_bootstrap"),
                resamples: Some(40),
            },
        };
        let bag = |e: ParamEstimate| RecordingFit {
            recording: 0,
            selected: vec![],
            params: TwinParams::default(),
            estimates: vec![e],
            error_before: ErrorSummary::default(),
            error_after: ErrorSummary::default(),
        };
        let u = spanning(
            &[est(0.3, 0.29, 0.31)],
            &[bag(est(0.12, 0.11, 0.13)), bag(est(0.5, 0.48, 0.52))],
        );
        assert_eq!(u.get(EffectName::OmegaGain, "gain"), Some([0.11, 0.52]));
        let none = Estimate {
            ci95: None,
            method: None,
            resamples: None,
            ..est(0.3, 0.0, 0.0).estimate
        };
        let joint_only = ParamEstimate {
            estimate: none,
            ..est(0.3, 0.0, 0.0)
        };
        assert!(spanning(&[joint_only], &[]).is_empty());
    }
}
