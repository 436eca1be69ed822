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
}
