//! The error every settings struct's `validate()` returns.

/// A setting has a value the code cannot run with; names the field so the params file can be
/// fixed without reading the source.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid setting `{field}`: {reason}")]
pub struct SettingsError {
    /// Dotted path of the field, e.g. `height_bands[1]` or `self_filter.x_max_m`.
    pub field: String,
    /// What is wrong with it, with the value found.
    pub reason: String,
}

impl SettingsError {
    /// An error for `field` with `reason`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The same error for a field of the settings section `section` (its path prefixed).
    pub fn within(mut self, section: &str) -> Self {
        self.field = format!("{section}.{}", self.field);
        self
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive_finite(field: &str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SettingsError::new(
            field,
            format!("must be finite and > 0, found {value}"),
        ))
    }
}

/// Checks that `value` is finite and not negative.
pub(crate) fn nonnegative_finite(field: &str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SettingsError::new(
            field,
            format!("must be finite and >= 0, found {value}"),
        ))
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SettingsError::new(
            field,
            format!("must be finite, found {value}"),
        ))
    }
}
