//! The robot twin: a planar model of the TerraSentia driven by (v, ω), built from small effects.
//!
//! State `s = (x, y, θ, v, ω)` (world pose, and the body's actual forward speed and yaw rate);
//! input `u = (v_cmd, ω_cmd)`. One [`Twin::step`] of `dt_s` runs, in this order:
//!
//! 1. **Command stage** (once per step, input held over the step): every effect's
//!    [`TwinEffect::command`] in list order turns the command into the actuator target `u*`
//!    (limits, ω gain, yaw bias; later: delay, deadband). Effects here may keep state.
//! 2. **Dynamics**, integrated with classic RK4 over the step. At each RK4 evaluation:
//!    - *rate stage*: the velocity derivative `(v̇, ω̇)` starts as the ideal actuator's, the
//!      constant ramp `(u* − (v₀, ω₀))/dt` that reaches the target exactly at the end of the
//!      step (RK4 integrates a constant exactly); each [`TwinEffect::rate`] in list order may
//!      replace it (a first-order lag: `(u* − v)/τ`) or modify it (an acceleration limit clamps,
//!      an external force adds);
//!    - *body stage*: the body velocity `(v_x, v_y, ω_b)` starts as `(v, 0, ω)`; each
//!      [`TwinEffect::body`] in list order may modify it (wheel slip scales it; later: lateral
//!      slip `v_y ∝ v·ω`);
//!    - pose kinematics: `ẋ = v_x cos θ − v_y sin θ`, `ẏ = v_x sin θ + v_y cos θ`, `θ̇ = ω_b`.
//! 3. **Post stage**: each [`TwinEffect::post`] in list order may constrain the new state (a
//!    velocity limit clamps v and ω).
//!
//! So the list order in `params/twin.yaml` matters only within a stage (e.g. a lag before an
//! acceleration limit so the limit clamps the lag's rate). Everything is f64, fixed step, no
//! randomness: the same inputs give bit-identical trajectories, and [`Twin::snapshot`] captures
//! the effects' internal state too, so a restored twin continues identically.
//!
//! Adding an effect (sysid's candidates): write `effects/<name>.rs` with a settings struct that
//! implements [`TwinEffect`], and add one line `<name> => <Type>` to the registry in
//! `effects/mod.rs`; it is then selectable as `<name>` in `effects:` with a `<name>:` sub-map.
mod effect;
pub mod effects;
mod model;
mod params;
mod state;
mod uncertainty;

pub use effect::TwinEffect;
pub use effects::{Effect, EffectName};
pub use model::{step_state, Twin, TwinSnapshot};
pub use params::TwinParams;
pub use state::{BodyVelocity, Rate, TwinInput, TwinState};
pub use uncertainty::Uncertainty;
