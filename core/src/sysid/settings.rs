//! Sysid settings, with documented defaults (the ones the tests and the README use).
use serde::{Deserialize, Serialize};

use crate::settings_error::{positive_finite, SettingsError};

/// Which information criterion ranks candidate effects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Akaike: `−2 ln L + 2k`.
    Aic,
    /// Bayesian (Schwarz): `−2 ln L + k ln N`.
    Bic,
}

/// Settings of [`identify`](super::identify).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SysidSettings {
    /// Resampling rate of odometry, Hz. Default 25.
    pub sample_rate_hz: f64,
    /// Largest gap between odometry messages to interpolate over, s. Default 0.2.
    pub max_gap_s: f64,
    /// A command older than this counts as zero (the base stops on a stale command), s.
    /// Default 1.0.
    pub cmd_timeout_s: f64,
    /// Length of a fit/validation block, s. Default 10.
    pub block_s: f64,
    /// Every n-th block is validation. Default 3.
    pub validation_every: usize,
    /// Length of an open-loop fit (and validation) window, s. Default 4.
    pub fit_window_s: f64,
    /// Horizon of the pose error, s. Default 2.
    pub horizon_s: f64,
    /// Spacing of the pose-error starts in validation blocks, s. Default 0.5.
    pub start_spacing_s: f64,
    /// Open-loop warm-up before a window that sets the twin's velocity and internal states, s.
    /// Default 1.0.
    pub warmup_s: f64,
    /// Below this |v| (command and measured) a sample is stationary, m/s. Default 0.02.
    pub stationary_v_m_s: f64,
    /// Below this |ω| (command and measured) a sample is stationary, rad/s. Default 0.05.
    pub stationary_omega_rad_s: f64,
    /// Levenberg–Marquardt iterations of a full refit. Default 25.
    pub max_iterations: usize,
    /// Iterations when screening one candidate. Default 8.
    pub screen_iterations: usize,
    /// Most effects to add. Default 6.
    pub max_effects: usize,
    /// Criterion ranking candidates. Default `bic`.
    pub criterion: Criterion,
    /// A candidate is added only if it lowers the criterion by more than this. Default 10
    /// (≈ a 1 % lower residual variance in one channel of 1000 samples).
    pub min_delta_ic: f64,
    /// Runners-up whose criterion change is within this share of the chosen candidate's are
    /// revisited after the search, each in its place with the whole chain refitted, and swapped
    /// in when the pose's multi-step output error prefers it (`search::revisit`); 0 = none.
    /// Default 0.1.
    pub tie_share: f64,
    /// Lags of the autocorrelation and Ljung–Box test, samples. Default 20.
    pub max_lag: usize,
    /// Lags of the cross-correlation, ± samples. Default 12.
    pub max_cross_lag: usize,
    /// Significance of the whiteness test. Default 0.01.
    pub alpha: f64,
    /// Smallest |ρ| reported as structure (besides being outside the bound). Default 0.2.
    pub min_report_rho: f64,
    /// Floor of a channel's residual RMS (weights and likelihood), in its unit. Default 1e-3.
    pub sigma_floor: f64,
    /// Use an IMU's gyro z for ω when the recording has one. Default true.
    pub use_gyro: bool,
    /// Block-bootstrap resamples of the fit windows behind each parameter's 95 % interval;
    /// 0 = no intervals. Default 40 (the 2.5/97.5 % percentiles are then the 2nd and 39th of
    /// 40 sorted refits; together with the identification about 1.5× its time alone).
    pub bootstrap_resamples: usize,
    /// Levenberg–Marquardt iterations of each bootstrap refit (it starts at the estimate, so
    /// few are needed). Default 6.
    pub bootstrap_iterations: usize,
    /// Seed of the bootstrap's resampling. Default 0.
    pub bootstrap_seed: u64,
    /// After the library, fit a residual that is still structured by sparse regression and add
    /// the terms as the twin effect `residual_terms` when they pass the criterion
    /// ([`discover`](super::discover)). Default true.
    pub discover: bool,
    /// Most terms discovery selects. Default 4.
    pub discovery_max_terms: usize,
    /// Smallest share of its channel's fit-residual sum of squares a term must remove to be
    /// selected. Default 0.05.
    pub discovery_min_gain: f64,
    /// Equal time spans of the recording the final chain is refitted on alone, to find
    /// parameters that drift ([`drift`](super::drift)); 0 or 1 = none. Default 3.
    pub drift_windows: usize,
}

impl Default for SysidSettings {
    fn default() -> Self {
        Self {
            sample_rate_hz: 25.0,
            max_gap_s: 0.2,
            cmd_timeout_s: 1.0,
            block_s: 10.0,
            validation_every: 3,
            fit_window_s: 4.0,
            horizon_s: 2.0,
            start_spacing_s: 0.5,
            warmup_s: 1.0,
            stationary_v_m_s: 0.02,
            stationary_omega_rad_s: 0.05,
            max_iterations: 25,
            screen_iterations: 8,
            max_effects: 6,
            criterion: Criterion::Bic,
            min_delta_ic: 10.0,
            tie_share: 0.1,
            max_lag: 20,
            max_cross_lag: 12,
            alpha: 0.01,
            min_report_rho: 0.2,
            sigma_floor: 1e-3,
            use_gyro: true,
            bootstrap_resamples: 40,
            bootstrap_iterations: 6,
            bootstrap_seed: 0,
            discover: true,
            discovery_max_terms: 4,
            discovery_min_gain: 0.05,
            drift_windows: 3,
        }
    }
}

impl SysidSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("sample_rate_hz", self.sample_rate_hz)?;
        positive_finite("max_gap_s", self.max_gap_s)?;
        positive_finite("cmd_timeout_s", self.cmd_timeout_s)?;
        positive_finite("block_s", self.block_s)?;
        positive_finite("fit_window_s", self.fit_window_s)?;
        positive_finite("horizon_s", self.horizon_s)?;
        positive_finite("start_spacing_s", self.start_spacing_s)?;
        positive_finite("sigma_floor", self.sigma_floor)?;
        if !(self.warmup_s.is_finite() && self.warmup_s >= 0.0) {
            return Err(SettingsError::new("warmup_s", "must be finite and >= 0"));
        }
        if self.validation_every < 2 {
            return Err(SettingsError::new(
                "validation_every",
                format!("must be >= 2, found {}", self.validation_every),
            ));
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(SettingsError::new("alpha", "must be in (0, 1)"));
        }
        if self.bootstrap_resamples > 0 && self.bootstrap_iterations == 0 {
            return Err(SettingsError::new(
                "bootstrap_iterations",
                "must be >= 1 when bootstrap_resamples > 0",
            ));
        }
        if !(self.discovery_min_gain.is_finite() && (0.0..1.0).contains(&self.discovery_min_gain)) {
            return Err(SettingsError::new(
                "discovery_min_gain",
                "must be in [0, 1)",
            ));
        }
        if self.discovery_max_terms > crate::twin::effects::MAX_TERMS {
            return Err(SettingsError::new(
                "discovery_max_terms",
                format!("must be <= {}", crate::twin::effects::MAX_TERMS),
            ));
        }
        if !(self.tie_share.is_finite() && (0.0..1.0).contains(&self.tie_share)) {
            return Err(SettingsError::new("tie_share", "must be in [0, 1)"));
        }
        if self.max_lag == 0 {
            return Err(SettingsError::new("max_lag", "must be >= 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tie_share_outside_0_1_is_named() {
        assert_eq!(SysidSettings::default().validate(), Ok(()));
        for bad in [-0.1, 1.0, f64::NAN] {
            let s = SysidSettings {
                tie_share: bad,
                ..SysidSettings::default()
            };
            let e = s.validate().expect_err("out of range");
            assert!(e.to_string().contains("tie_share"), "{e}");
        }
    }
}
