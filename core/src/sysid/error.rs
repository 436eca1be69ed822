//! What can go wrong in system identification.
use crate::settings_error::SettingsError;

/// A sysid run could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SysidError {
    /// A setting (sysid's or the twin's) is unusable.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// A recording has too few usable messages of a kind.
    #[error("recording {recording}: {what}")]
    NotEnoughData {
        /// Index of the recording (bag) in the input.
        recording: usize,
        /// What is missing.
        what: String,
    },
    /// After splitting, the fit or the validation part has no usable window.
    #[error(
        "no usable {0} windows (is the data long enough and moving? see block_s, fit_window_s)"
    )]
    NoWindows(&'static str),
    /// Too few fit windows to resample (bootstrap) or to fit one recording alone.
    #[error(
        "{}{windows} moving fit window(s) of {window_s} s: a bootstrap interval needs >= 2 \
         (record longer, shorten fit_window_s, or set bootstrap_resamples: 0 for no intervals)",
        in_recording(*.recording)
    )]
    TooFewBlocks {
        /// The recording fitted alone, if it was one.
        recording: Option<usize>,
        /// Fit windows it has.
        windows: usize,
        /// Their length, s.
        window_s: f64,
    },
    /// Identifying one recording alone failed.
    #[error("recording {recording} alone: {error}")]
    Recording {
        /// Index of the recording in the input.
        recording: usize,
        /// Why (in its message already, so not a `source`).
        error: Box<SysidError>,
    },
}

fn in_recording(r: Option<usize>) -> String {
    r.map(|r| format!("recording {r}: ")).unwrap_or_default()
}
