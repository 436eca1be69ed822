//! The NMPC's prediction model: unicycle kinematics with a first-order lag on each input.
//!
//! State `x = (x_m, y_m, θ_rad, v_m_s, ω_rad_s)`, input `u = (v_cmd, ω_cmd)`:
//!
//! ```text
//! ẋ = v cos θ    ẏ = v sin θ    θ̇ = ω
//! v̇ = (v_cmd − v) / τ_v          ω̇ = (g_ω ω_cmd − ω) / τ_ω
//! ```
//!
//! discretized with `substeps` classic RK4 steps over `dt` (input held constant). The Jacobian
//! of the discrete map is propagated through the RK4 stages (forward sensitivities), so it is
//! the exact derivative of the map the OCP uses, not a finite difference.
//!
//! These are the twin's kinematics and actuator lag. The parameters are the NMPC's own, or
//! the twin's ([`LagModelParams::from_twin`], `model_from_twin` in `params/nmpc_expert.yaml`)
//! so that a robot calibrated with `phantom sysid` is also predicted with what was measured.
use serde::{Deserialize, Serialize};

use crate::settings_error::{positive_finite, SettingsError};

/// Number of states: x, y, θ, v, ω.
pub const NX: usize = 5;
/// Number of inputs: v_cmd, ω_cmd.
pub const NU: usize = 2;
/// A model state `(x_m, y_m, θ_rad, v_m_s, ω_rad_s)`.
pub type State = [f64; NX];
/// A model input `(v_cmd_m_s, ω_cmd_rad_s)`.
pub type Input = [f64; NU];
/// Jacobian of the discrete map with respect to `(x, u)`, row-major: `J[i][j] = ∂x⁺_i/∂(x,u)_j`.
pub type Jacobian = [[f64; NX + NU]; NX];

/// Parameters of the lag model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LagModelParams {
    /// Time constant of the linear-velocity response, s. Default 0.25 (skid-steer rovers
    /// answer a velocity step in tenths of a second).
    pub tau_v_s: f64,
    /// Time constant of the yaw-rate response, s. Default 0.15.
    pub tau_omega_s: f64,
    /// Steady-state yaw rate per commanded yaw rate, 1. Default 1.0 (skid-steer robots measure
    /// 1/1.1 to 1/1.9; the twin's sysid value belongs here).
    pub omega_gain: f64,
}

impl Default for LagModelParams {
    fn default() -> Self {
        Self {
            tau_v_s: 0.25,
            tau_omega_s: 0.15,
            omega_gain: 1.0,
        }
    }
}

/// A lag the twin does not model (its τ is 0, or `first_order_lag` is not in its chain) is
/// predicted with this τ: an answer within one twin step, still a well-posed ODE.
pub const IDEAL_AXIS_TAU_S: f64 = 0.01;

impl LagModelParams {
    /// The twin's actuator lag and yaw-rate gain, where its effect chain has them (an effect
    /// left out of the chain is ideal: τ → [`IDEAL_AXIS_TAU_S`], gain 1). Effects the lag model
    /// cannot express (slip, delay, limits) stay the NMPC's to absorb through feedback.
    pub fn from_twin(twin: &crate::twin::TwinParams) -> Self {
        use crate::twin::EffectName;
        let has = |e: EffectName| twin.effects.contains(&e);
        let tau = |t: f64| {
            if has(EffectName::FirstOrderLag) && t > 0.0 {
                t
            } else {
                IDEAL_AXIS_TAU_S
            }
        };
        Self {
            tau_v_s: tau(twin.first_order_lag.tau_v_s),
            tau_omega_s: tau(twin.first_order_lag.tau_omega_s),
            omega_gain: if has(EffectName::OmegaGain) {
                twin.omega_gain.gain
            } else {
                1.0
            },
        }
    }

    /// Checks every field; the error names the first bad one (relative to this struct).
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive_finite("tau_v_s", self.tau_v_s)?;
        positive_finite("tau_omega_s", self.tau_omega_s)?;
        positive_finite("omega_gain", self.omega_gain)?;
        Ok(())
    }
}

/// The lag model with its discretization.
#[derive(Debug, Clone, PartialEq)]
pub struct LagModel {
    params: LagModelParams,
}

impl LagModel {
    /// A model with `params` (validate them first; a non-positive τ gives non-finite states).
    pub fn new(params: LagModelParams) -> Self {
        Self { params }
    }

    /// The parameters.
    pub fn params(&self) -> &LagModelParams {
        &self.params
    }

    /// The continuous-time vector field `f(x, u)`.
    pub fn derivative(&self, x: &State, u: &Input) -> State {
        let p = &self.params;
        let (s, c) = x[2].sin_cos();
        [
            x[3] * c,
            x[3] * s,
            x[4],
            (u[0] - x[3]) / p.tau_v_s,
            (p.omega_gain * u[1] - x[4]) / p.tau_omega_s,
        ]
    }

    /// `∂f/∂(x, u)` at `(x, ·)` (f is affine in u, so u does not enter).
    fn derivative_jacobian(&self, x: &State) -> Jacobian {
        let p = &self.params;
        let (s, c) = x[2].sin_cos();
        let mut j = [[0.0; NX + NU]; NX];
        j[0][2] = -x[3] * s;
        j[0][3] = c;
        j[1][2] = x[3] * c;
        j[1][3] = s;
        j[2][4] = 1.0;
        j[3][3] = -1.0 / p.tau_v_s;
        j[3][5] = 1.0 / p.tau_v_s;
        j[4][4] = -1.0 / p.tau_omega_s;
        j[4][6] = p.omega_gain / p.tau_omega_s;
        j
    }

    /// `x(t + dt)` from `x(t)` under constant `u`, by `substeps` RK4 steps.
    pub fn step(&self, x: &State, u: &Input, dt_s: f64, substeps: usize) -> State {
        let n = substeps.max(1);
        let h = dt_s / n as f64;
        let mut x = *x;
        for _ in 0..n {
            let k1 = self.derivative(&x, u);
            let k2 = self.derivative(&axpy(&x, 0.5 * h, &k1), u);
            let k3 = self.derivative(&axpy(&x, 0.5 * h, &k2), u);
            let k4 = self.derivative(&axpy(&x, h, &k3), u);
            for i in 0..NX {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        x
    }

    /// [`Self::step`] and its exact Jacobian with respect to `(x, u)`.
    pub fn step_with_jacobian(
        &self,
        x: &State,
        u: &Input,
        dt_s: f64,
        substeps: usize,
    ) -> (State, Jacobian) {
        let n = substeps.max(1);
        let h = dt_s / n as f64;
        let mut x = *x;
        // S = ∂x/∂(x₀, u), starting at [I | 0].
        let mut s = [[0.0; NX + NU]; NX];
        for (i, row) in s.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        for _ in 0..n {
            // Stage i: kᵢ = f(xᵢ, u), ∂kᵢ = Jf(xᵢ)·[Sᵢ; 0 I] with Sᵢ = ∂xᵢ.
            let stage = |xi: &State, si: &Jacobian| -> (State, Jacobian) {
                let k = self.derivative(xi, u);
                let jf = self.derivative_jacobian(xi);
                let mut dk = [[0.0; NX + NU]; NX];
                for r in 0..NX {
                    for c in 0..NX + NU {
                        let mut acc = if c >= NX { jf[r][c] } else { 0.0 };
                        for m in 0..NX {
                            acc += jf[r][m] * si[m][c];
                        }
                        dk[r][c] = acc;
                    }
                }
                (k, dk)
            };
            let (k1, d1) = stage(&x, &s);
            let (k2, d2) = stage(&axpy(&x, 0.5 * h, &k1), &maxpy(&s, 0.5 * h, &d1));
            let (k3, d3) = stage(&axpy(&x, 0.5 * h, &k2), &maxpy(&s, 0.5 * h, &d2));
            let (k4, d4) = stage(&axpy(&x, h, &k3), &maxpy(&s, h, &d3));
            for i in 0..NX {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                for c in 0..NX + NU {
                    s[i][c] += h / 6.0 * (d1[i][c] + 2.0 * d2[i][c] + 2.0 * d3[i][c] + d4[i][c]);
                }
            }
        }
        (x, s)
    }
}

fn axpy(x: &State, a: f64, y: &State) -> State {
    std::array::from_fn(|i| x[i] + a * y[i])
}

fn maxpy(x: &Jacobian, a: f64, y: &Jacobian) -> Jacobian {
    std::array::from_fn(|i| std::array::from_fn(|j| x[i][j] + a * y[i][j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_central_differences() {
        let m = LagModel::new(LagModelParams {
            omega_gain: 0.8,
            ..LagModelParams::default()
        });
        let x = [0.3, -1.0, 0.7, 0.5, -0.4];
        let u = [0.9, 1.2];
        let (_, j) = m.step_with_jacobian(&x, &u, 0.2, 2);
        let eps = 1e-6;
        for c in 0..NX + NU {
            let (mut xp, mut up, mut xm, mut um) = (x, u, x, u);
            if c < NX {
                xp[c] += eps;
                xm[c] -= eps;
            } else {
                up[c - NX] += eps;
                um[c - NX] -= eps;
            }
            let fp = m.step(&xp, &up, 0.2, 2);
            let fm = m.step(&xm, &um, 0.2, 2);
            for r in 0..NX {
                let fd = (fp[r] - fm[r]) / (2.0 * eps);
                assert!(
                    (fd - j[r][c]).abs() < 1e-7,
                    "J[{r}][{c}] {} vs {fd}",
                    j[r][c]
                );
            }
        }
    }

    #[test]
    fn lag_converges_to_the_command() {
        let m = LagModel::new(LagModelParams::default());
        let mut x = [0.0; NX];
        for _ in 0..50 {
            x = m.step(&x, &[0.6, 0.0], 0.2, 2);
        }
        assert!((x[3] - 0.6).abs() < 1e-9);
        assert!(
            (x[0] - (10.0 * 0.6 - 0.6 * 0.25)).abs() < 1e-3,
            "x = {}",
            x[0]
        );
    }
}
