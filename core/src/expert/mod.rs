//! Experts whose demonstrations Stage I imitates: an NMPC waypoint follower and a row-change
//! heuristic. Both are plain structs stepped with the robot state and the time.
//!
//! # The NMPC's optimal control problem
//!
//! State `x = (x, y, θ, v, ω)`, input `u = (v_cmd, ω_cmd)`, model [`model`] (unicycle behind a
//! command map — yaw-rate gain, yaw bias, left/right asymmetry, speed slip — and a first-order
//! lag per axis), discretized by multiple shooting: `x_{k+1} = F(x_k, u_k)` with `F` the exact
//! lag and heading and a position quadrature of `integrator_substeps` substeps over `dt_s`.
//! Under a transport delay `F` takes the inputs sent `delay_s` earlier, the first ones already
//! sent ([`ocp`]). Given the measured state `x̂`, the last command `u₋₁` and the reference
//! samples `r_k = (x_k^r, y_k^r, θ_k^r, v_k^r)`, k = 0..N:
//!
//! ```text
//! min  Σ_{k=0}^{N−1} [ w_pos ‖p_k − p_k^r‖² + w_θ (θ_k − θ_k^r)² + w_v (v_k − v_k^r)²
//!                     + w_vc (v_cmd,k − v_k^r)² + w_ωc ω_cmd,k²
//!                     + w_dv (v_cmd,k − v_cmd,k−1)² + w_dω (ω_cmd,k − ω_cmd,k−1)² ]
//!      + W_pos ‖p_N − p_N^r‖² + W_θ (θ_N − θ_N^r)² + W_v (v_N − v_N^r)²
//! s.t. x₀ = x̂,   x_{k+1} = F(x_k, u_k)                               k = 0..N−1
//!      v_min ≤ v_cmd,k ≤ v_max,   |ω_cmd,k| ≤ ω_max
//!      |v_cmd,k − v_cmd,k−1| ≤ a_max dt,   |ω_cmd,k − ω_cmd,k−1| ≤ α_max dt
//! ```
//!
//! (`p = (x, y)`, `u₋₁` the previous command, `θ^r` unwrapped to the branch of `θ̂`.) The cost
//! is a convex quadratic in the variables, so Gauss-Newton is exact for it: each SQP iteration
//! linearizes only the dynamics at the current iterate and solves the QP for the new iterate
//! (full step). A control step is one such QP (real-time iteration, linearized at the previous
//! solution shifted by one stage, see [`ocp::Trajectory::shift`]) or, in `converge` mode, QPs
//! until the step is below a tolerance — a KKT point of the nonlinear problem.
//!
//! The reference is the waypoint polyline sampled at `v_ref·dt` ([`reference`]); the window
//! starts at the sample closest to the robot, so stage k asks to be `k·v_ref·dt` ahead of it.
//! When a QP fails (any clarabel status but Solved/AlmostSolved, or non-finite data) the
//! expert brakes: each axis moves toward zero by at most its rate limit per step.
pub mod model;
pub mod nmpc;
pub mod ocp;
pub mod reference;
pub mod row_change;
pub mod settings;
pub mod status;

pub use model::{Input, LagModel, LagModelParams, State, NU, NX};
pub use nmpc::{NmpcError, NmpcExpert, NmpcOutput, RobotState};
pub use ocp::{ocp_cost, Ocp, OcpBuildError, Trajectory};
pub use reference::{RefPoint, ReferenceError, ReferencePath};
pub use row_change::{
    RowChange, RowChangeOutput, RowChangePhase, RowChangeSettings, TurnDirection,
};
pub use settings::{NmpcExpertParams, NmpcSettings, SqpMode};
pub use status::{BrakeReason, NmpcStatus, QpFailure, SqpOutcome};
