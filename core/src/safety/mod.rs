//! The safety filter between whatever computes a velocity command and `/cmd_vel`.
//!
//! Per call, with `u_k = (v, ω)` asked at time `t_k` and `y_{k-1}` the previous output:
//!
//! - **zero** (`y_k = 0`, at once, no ramp) when any required input's last stamp is further
//!   than its timeout from `t_k`, or was never received, when `u_k` is not finite, or when time
//!   went backwards;
//! - otherwise **clamp** `|v| ≤ max_v_m_s`, `|ω| ≤ max_omega_rad_s`, then **rate-limit**
//!   `|y_k − y_{k-1}| ≤ a_max·Δt` per axis, with `Δt = min(t_k − t_{k-1}, max_rate_dt_s)`.
//!
//! The output is always finite and within the limits; the [`SafetyStatus`] says what was done
//! and why, for logs and diagnostics. It is a value, not an error: a zeroed command is the
//! filter working.
mod filter;
mod settings;
mod status;

pub use filter::{SafetyFilter, VelocityCommand};
pub use settings::{SafetyInput, SafetySettings};
pub use status::{Limited, SafetyStatus, ZeroReason};
