//! The report, serialised exactly as `phantom sysid --json` writes it:
//! `{"effects":[{"name","params","evidence"}],"error_before":{"v_rmse","w_rmse","pose_err"},
//! "error_after":{..},"residual_white":bool,"unexplained":[..]}`; each effect also has
//! `"uncertainty":{param:{"value","ci95":[lo,hi],"method","resamples"}}` when intervals were
//! computed. Recordings identified one by one ([`per_recording`](super::per_recording)) add
//! `"selected_by":[recording..]` to each effect and `"per_bag":[{"recording","bag","selected",
//! "effects":{name:{param:{..}}},"error_before","error_after"}]`.
use std::collections::BTreeMap;

use serde::Serialize;

use super::uncertainty::{ByEffect, Estimate};

/// Validation errors of one model.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ErrorSummary {
    /// RMSE of the forward speed over the open-loop validation windows, m/s.
    pub v_rmse: f64,
    /// RMSE of the yaw rate over the open-loop validation windows, rad/s.
    pub w_rmse: f64,
    /// Mean position error after the horizon (default 2 s) from each validation start, m.
    pub pose_err: f64,
}

/// Why an effect was added.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evidence {
    /// The ranking criterion (`aic` or `bic`).
    pub criterion: &'static str,
    /// Change of that criterion on validation data when added (negative = better).
    pub delta_ic: f64,
    /// Change of AIC.
    pub delta_aic: f64,
    /// Change of BIC.
    pub delta_bic: f64,
    /// Validation errors before adding it.
    pub error_before: ErrorSummary,
    /// Validation errors after adding it and refitting everything.
    pub error_after: ErrorSummary,
    /// The criterion change every candidate screened in this round would have given.
    pub ranking: BTreeMap<String, f64>,
}

/// One effect found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Effect {
    /// Vocabulary name (`delay`, `yaw_gain`, ...).
    pub name: String,
    /// Fitted parameters, by the twin effect's field names (final values after all refits).
    pub params: BTreeMap<String, f64>,
    /// The evidence.
    pub evidence: Evidence,
    /// Each parameter's value and 95 % interval, by the same names as `params`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub uncertainty: BTreeMap<String, Estimate>,
    /// Recordings identified one by one: those whose own search selected it, the one it
    /// helped most first (`evidence` is that one's).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub selected_by: Vec<usize>,
    /// What it likely is, in words (`a constant force of 0.8 N toward world +y ...: a side
    /// slope?`), for the effects whose fitted values say more than their name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub says: Option<String>,
}

/// One recording (bag) fitted alone with the twin's chain: the effects the recordings selected
/// alone, less those none of them needs beside the others.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BagFit {
    /// Index of the recording in the input (the order of the bags on the command line).
    pub recording: usize,
    /// The bag's name, when the caller gives one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bag: Option<String>,
    /// The effects its own search selected, in the order it added them.
    pub selected: Vec<String>,
    /// `effect: {param: estimate}` of the union chain fitted on it alone.
    pub effects: ByEffect,
    /// Its validation errors with the model given.
    pub error_before: ErrorSummary,
    /// Its validation errors with the union chain fitted on it alone.
    pub error_after: ErrorSummary,
}

/// An effect some recording selected alone that the union of all of theirs does without.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dropped {
    /// Vocabulary name.
    pub name: String,
    /// The largest change of the validation criterion on one recording when it was dropped
    /// (each recording refitted without it; below `min_delta_ic`).
    pub delta_ic: f64,
    /// That recording.
    pub recording: usize,
}

/// Structure left in the validation residual.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unexplained {
    /// Residual channel: `v`, `w` or `vy`.
    pub channel: &'static str,
    /// `mean` (an offset; `rho` = mean/RMS), `autocorrelation` (not white) or
    /// `cross_correlation` (with `signal`).
    pub kind: &'static str,
    /// Lags (samples) where |ρ| exceeds the 95 % bound (autocorrelation), or the lag of the
    /// largest |ρ| (cross-correlation; > 0: the signal leads).
    pub lags: Vec<i64>,
    /// The same lags in seconds.
    pub lags_s: Vec<f64>,
    /// The largest |ρ| (signed).
    pub rho: f64,
    /// The 95 % bound `1.96/√N`.
    pub bound: f64,
    /// Ljung–Box Q over the tested lags (autocorrelation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ljung_box_q: Option<f64>,
    /// Its p-value.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p_value: Option<f64>,
    /// The correlated signal (cross-correlation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signal: Option<&'static str>,
    /// One line for people.
    pub text: String,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Effects added, in order.
    pub effects: Vec<Effect>,
    /// Validation errors of the model given (before any fit).
    pub error_before: ErrorSummary,
    /// Validation errors of the final model.
    pub error_after: ErrorSummary,
    /// Whether the final validation residual passed the whiteness and correlation tests.
    pub residual_white: bool,
    /// What the final model does not explain.
    pub unexplained: Vec<Unexplained>,
    /// Each recording fitted alone (empty unless asked for).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_bag: Vec<BagFit>,
    /// Recordings identified one by one: effects one of them selected that the union did
    /// without.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dropped: Vec<Dropped>,
    /// What discovery selected beyond the library and whether it was kept (absent when the
    /// residual was white after the library, or discovery selected nothing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub discovery: Option<super::discover::Discovery>,
    /// The chain refitted on time spans of the recording and the parameters that drift
    /// (absent with `drift_windows` < 2 or too little data).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub windowed: Option<super::drift::Windowed>,
}
