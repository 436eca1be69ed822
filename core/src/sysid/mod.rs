//! System identification: fit the twin to measured (command, odometry) data, find what it is
//! missing, add it, and say what is still unexplained.
//!
//! **Data** ([`data`]): commands are held (zero-order hold on receive time, which is what the
//! robot acts on) and odometry is linearly interpolated onto a fixed grid of rate
//! `sample_rate_hz`; the twin steps `substeps` times per sample with the command re-read at each
//! substep. Samples whose odometry neighbours are further apart than `max_gap_s` are invalid.
//! The grid is cut into time blocks; every `validation_every`-th block is validation data and is
//! never fitted.
//!
//! **Model and residual** ([`simulate`]): from a window start the twin is run open loop (output
//! error). Its velocity states come from a `warmup_s` open-loop run before the start (so a noisy
//! measured velocity does not seed the window), its pose is the measured pose. The residual is
//! `e = y_meas − y_twin` on the channels `y = (v, ω, v_y)` (body-frame odometry twist; ω from
//! the IMU gyro when one is recorded). Windows of `fit_window_s` tile the fit blocks (windows
//! where nothing moves are skipped); the same tiling of the validation blocks (stationary ones
//! kept) gives the validation residual; the pose error is ‖p_twin − p_meas‖ after `horizon_s`
//! from starts every `start_spacing_s` in the validation blocks.
//!
//! **Fit** ([`lm`], [`fit`]): the parameters θ of the effects in the chain minimise
//! `Σ_c Σ_t (e_c,t(θ)/σ_c)²`, σ_c the per-channel residual RMS of the model before the fit,
//! by Levenberg–Marquardt with forward-difference Jacobians over the simulation, inside box
//! bounds.
//!
//! **Selection** ([`search`]): with Gaussian residuals of unknown per-channel variance the
//! validation log-likelihood is `−2 ln L = Σ_c N_c ln(RSS_c/N_c)`; AIC adds `2k`, BIC `k ln N`
//! (k fitted parameters, N validation samples). Each [`candidates`] effect not in the chain is
//! fitted (its own parameters, the rest held), the one lowering the criterion most by more than
//! `min_delta_ic` is added, everything is refitted, and this repeats until the validation
//! residual is white ([`stats`]: autocorrelation within ±1.96/√N, Ljung–Box p ≥ `alpha`, no
//! cross-correlation with the input signals) or nothing improves. A step's runners-up within
//! `tie_share` of its choice are then revisited with the whole chain in place: swapped in when
//! the pose's multi-step output error on the fit blocks (`n ln(Σ‖Δp‖²/n) + k ln n` over the
//! `horizon_s` position errors) falls by more than `min_delta_ic` and the validation criterion
//! rises by less than that ([`search`]).
//!
//! **Discovery** ([`discover`]): when the residual is still structured after the library, it
//! is regressed on a library of terms (v, ω, commands, v·ω, |v|, direction, sin/cos heading) by
//! greedy forward selection under the same criterion; the selected terms become the twin
//! effect `residual_terms`, kept only if the validation criterion drops by `min_delta_ic`.
//!
//! **Drift** ([`drift`]): the final chain refitted on equal time spans of the recording; a
//! parameter whose spans' 95 % intervals do not overlap is reported with its trend.
//!
//! **Uncertainty** ([`uncertainty`]): a 95 % interval per fitted parameter by a block bootstrap
//! over the fit windows, for the twin file's `uncertainty:` section.
//!
//! **Several systems** ([`per_recording`]): recordings that differ (one robot on several
//! terrains) each select their own effects; the union of those is refitted on each recording
//! and on all, and the ranges span every recording's values.
pub mod candidates;
pub mod data;
pub mod diagnose;
pub mod discover;
pub mod drift;
pub mod error;
pub mod fit;
pub mod lm;
pub mod per_recording;
pub mod report;
pub mod search;
pub mod settings;
pub mod simulate;
pub mod stats;
pub mod uncertainty;

pub use data::{CmdSample, Dataset, GyroSample, OdomSample, Recording};
pub use discover::Discovery;
pub use drift::{Drift, PiecewiseError, SpanFit, Windowed};
pub use error::SysidError;
pub use per_recording::{identify_per_recording, spanning, PerRecording, RecordingFit};
pub use report::{BagFit, Dropped, Effect as ReportEffect, ErrorSummary, Report, Unexplained};
pub use search::{identify, Outcome};
pub use settings::SysidSettings;
pub use uncertainty::{Estimate, ParamEstimate};
