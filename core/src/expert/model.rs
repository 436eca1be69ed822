//! The NMPC's prediction model: unicycle kinematics behind the actuator effects `phantom sysid`
//! identifies that a smooth prediction can express.
//!
//! State `x = (x_m, y_m, θ_rad, v_m_s, ω_rad_s)`, input `u = (v_cmd, ω_cmd)`. The command
//! reaches the actuators `delay_s` after it was sent and is turned into the target `a`:
//!
//! ```text
//! a_v = v_cmd (1 − k_s |v_cmd|)                 speed slip
//!       + τ_v F·(cos θ, sin θ)/m                a constant world-frame force (a side slope)
//!       + c (1 + k |ω|) F·(cos θ, sin θ)        the creep that force causes (servo yield)
//!       + Σ c_i f_i(x, u)                       discovered terms on v
//! a_ω = g ω_cmd + b + k_a v_cmd                 yaw-rate gain, yaw bias, left/right asymmetry
//!       + Σ c_i f_i(x, u)                       discovered terms on ω
//! v̇ = (a_v − v) / τ_v     ω̇ = (a_ω − ω) / τ_ω   first-order lag (τ = 0: the state is a)
//! v_y = η_v (Σ c_i f_i(x) + k_y v ω) + c_y (1 + k |ω|) F·(−sin θ, cos θ)
//!                                               lateral terms, lateral slip, sideways creep
//! ẋ = v cos θ − v_y sin θ    ẏ = v sin θ + v_y cos θ    θ̇ = ω
//! ```
//!
//! The state's v and ω are what odometry measures, the body's. Wheel slip (`η_v`, `η_ω`: the
//! body moves at a fraction of what the wheels do) scales the wheels' targets into the body's,
//! `a = η (a_wheels)`, the lag being the same; the creep is added after it, as sysid's chain
//! orders the body stage (discovered terms and lateral slip, then wheel slip, then the force).
//! The terms' and the creep's v and ω are the wheels', `v/η_v` and `ω/η_ω`.
//!
//! The force enters as the twin has it, `v̇ = (a_v − v)/τ_v + F_θ/m = (a_v + τ_v F_θ/m − v)/τ_v`;
//! it and the discovered terms (the twin's `residual_terms` on v and ω, functions of the state
//! and the command) are evaluated at each substep's start state and held over it, so the
//! substep stays exact in the lag, and their derivatives with respect to the state enter the
//! Jacobian through the chain rule. The lateral velocity `v_y` is evaluated the same way, at
//! each substep's start state, and held over it.
//!
//! # Discretization
//!
//! The target is held over each of `substeps` equal substeps of length h (a shooting interval
//! the delay splits is two segments, each with its own held command: [`LagModel::interval`]).
//! Within a substep the lag is solved exactly, `v(t) = a_v + (v₀ − a_v) e^{−t/τ_v}`, and so
//! is the heading, `θ(t) = θ₀ + a_ω t + (ω₀ − a_ω) τ_ω (1 − e^{−t/τ_ω})`. Only the position
//! needs a quadrature: `x(h) = x₀ + ∫ v(t) cos θ(t) dt` with `cos θ` interpolated by the
//! quadratic through t = 0, h/2, h and the product with the exponential integrated exactly
//! (an exponentially fitted Simpson rule: Simpson's for a constant v, exact for a constant θ).
//! Every factor is an exponential of −h/τ ≤ 0, so the map is stable for any τ ≥ 0 — an
//! explicit Runge-Kutta on `v̇ = (a − v)/τ` diverges once h/τ passes ≈ 2.8, which is what the
//! τ_ω of 0.0115 s that sysid measured on a skid-steer did with RK4 at h = 0.1 s — and
//! continuous as τ → 0. Its Jacobian is the exact derivative of this map (closed form), not a
//! finite difference.
//!
//! The parameters are the NMPC's own, or the twin's ([`LagModelParams::from_twin`],
//! `model_from_twin` in `params/nmpc_expert.yaml`) so that a robot calibrated with `phantom
//! sysid` is also predicted with what was measured. The twin's limits become the QP's bounds
//! ([`super::NmpcSettings::with_twin`]).
use serde::{Deserialize, Serialize};

use crate::settings_error::{finite, nonnegative_finite, positive_finite, SettingsError};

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
/// Jacobian of a delayed interval with respect to `(x, u_new, u_old)` ([`LagModel::interval`]).
pub type IntervalJacobian = [[f64; NX + 2 * NU]; NX];

/// Parameters of the prediction model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LagModelParams {
    /// Time constant of the linear-velocity response, s, ≥ 0 (0: the speed is its target at
    /// once). Default 0.25 (skid-steer rovers answer a velocity step in tenths of a second).
    pub tau_v_s: f64,
    /// Time constant of the yaw-rate response, s, ≥ 0. Default 0.15.
    pub tau_omega_s: f64,
    /// Steady-state yaw rate per commanded yaw rate, 1. Default 1.0 (skid-steer robots measure
    /// 1/1.1 to 1/1.9; the twin's sysid value belongs here).
    pub omega_gain: f64,
    /// Yaw rate the robot turns at under a straight command, rad/s, + = left. Default 0.
    pub yaw_bias_rad_s: f64,
    /// Left/right asymmetry: yaw rate per commanded forward speed, rad/m. Default 0.
    pub omega_per_v_rad_m: f64,
    /// Speed slip: fraction of the forward target lost per m/s, s/m, |k| ≤ 1. Default 0.
    pub speed_slip_s_m: f64,
    /// Transport delay from the command to the actuators, s, in [0, 2]. Default 0.
    pub delay_s: f64,
    /// World x component of a constant external force, N. Default 0.
    pub force_x_n: f64,
    /// World y component of that force, N. Default 0.
    pub force_y_n: f64,
    /// Mass the force accelerates, kg, > 0. Default 14.5 (TerraSentia).
    pub mass_kg: f64,
    /// Forward creep per newton of that force along the heading, m/s/N, ≥ 0 (the twin's
    /// `external_force.longitudinal_compliance_m_s_n`: the servos yield under the load).
    /// Default 0.
    pub force_creep_m_s_n: f64,
    /// Growth of that creep per rad/s of yaw rate, s/rad, ≥ 0 (skid turns slide). Default 0.
    pub force_turn_creep_s_rad: f64,
    /// Sideways creep per newton of that force across the heading, m/s/N, ≥ 0 (the twin's
    /// `external_force.lateral_compliance_m_s_n`). Default 0.
    pub force_lateral_creep_m_s_n: f64,
    /// Lateral slip: lateral velocity per (v·ω), s (the twin's `lateral_slip.k_s`), |k| ≤ 1.
    /// Default 0.
    pub lateral_slip_s: f64,
    /// Body speed per wheel speed, η_v in (0, 1.5] (the twin's `wheel_slip.v_efficiency`).
    /// Default 1.
    pub v_efficiency: f64,
    /// Body yaw rate per wheel yaw rate, η_ω in (0, 1.5] (`wheel_slip.omega_efficiency`).
    /// Default 1.
    pub omega_efficiency: f64,
    /// Discovered terms added to the v and ω targets and to the lateral velocity (the twin's
    /// `residual_terms`). Default none.
    pub terms: Vec<crate::twin::effects::Term>,
    /// The clock τ the terms that read it are evaluated at, s: the twin's (the end of the
    /// recording they were fitted on, the robot as last recorded), held over the horizon.
    /// Default 0.
    pub terms_tau_s: f64,
}

impl Default for LagModelParams {
    fn default() -> Self {
        Self {
            tau_v_s: 0.25,
            tau_omega_s: 0.15,
            omega_gain: 1.0,
            yaw_bias_rad_s: 0.0,
            omega_per_v_rad_m: 0.0,
            speed_slip_s_m: 0.0,
            delay_s: 0.0,
            force_x_n: 0.0,
            force_y_n: 0.0,
            mass_kg: 14.5,
            force_creep_m_s_n: 0.0,
            force_turn_creep_s_rad: 0.0,
            force_lateral_creep_m_s_n: 0.0,
            lateral_slip_s: 0.0,
            v_efficiency: 1.0,
            omega_efficiency: 1.0,
            terms: vec![],
            terms_tau_s: 0.0,
        }
    }
}

impl LagModelParams {
    /// The twin's actuator effects that the model expresses, composed in the twin's chain
    /// order (a gain listed after a bias scales the bias too). An effect left out of the chain
    /// is ideal: τ 0, gain 1, no bias, asymmetry, slip or delay. The twin's limits are the
    /// QP's business ([`super::NmpcSettings::with_twin`]); the external force, wheel and
    /// lateral slip and the discovered terms are predicted (module docs, in sysid's body-stage
    /// order whatever the chain's). A deadband (not differentiable at the zero command the QP
    /// linearizes around) is not: feedback absorbs it.
    pub fn from_twin(twin: &crate::twin::TwinParams) -> Self {
        use crate::twin::EffectName;
        let mut m = Self {
            tau_v_s: 0.0,
            tau_omega_s: 0.0,
            omega_gain: 1.0,
            yaw_bias_rad_s: 0.0,
            omega_per_v_rad_m: 0.0,
            speed_slip_s_m: 0.0,
            delay_s: 0.0,
            ..Self::default()
        };
        for e in &twin.effects {
            match e {
                EffectName::FirstOrderLag => {
                    m.tau_v_s = twin.first_order_lag.tau_v_s;
                    m.tau_omega_s = twin.first_order_lag.tau_omega_s;
                }
                EffectName::OmegaGain => {
                    let g = twin.omega_gain.gain;
                    m.omega_gain *= g;
                    m.yaw_bias_rad_s *= g;
                    m.omega_per_v_rad_m *= g;
                }
                EffectName::YawBias => m.yaw_bias_rad_s += twin.yaw_bias.bias_rad_s,
                EffectName::LrAsymmetry => {
                    m.omega_per_v_rad_m += twin.lr_asymmetry.omega_per_v_rad_m;
                }
                EffectName::SpeedSlip => m.speed_slip_s_m = twin.speed_slip.k_s_m,
                EffectName::TransportDelay => m.delay_s = twin.transport_delay.delay_s,
                EffectName::ExternalForce => {
                    m.force_x_n = twin.external_force.force_x_n;
                    m.force_y_n = twin.external_force.force_y_n;
                    m.mass_kg = twin.external_force.mass_kg;
                    m.force_creep_m_s_n = twin.external_force.longitudinal_compliance_m_s_n;
                    m.force_turn_creep_s_rad = twin.external_force.turn_creep_s_rad;
                    m.force_lateral_creep_m_s_n = twin.external_force.lateral_compliance_m_s_n;
                }
                EffectName::ResidualTerms => {
                    m.terms = twin.residual_terms.terms.clone();
                    m.terms_tau_s = twin.residual_terms.tau();
                }
                EffectName::LateralSlip => m.lateral_slip_s = twin.lateral_slip.k_s,
                EffectName::WheelSlip => {
                    m.v_efficiency = twin.wheel_slip.v_efficiency;
                    m.omega_efficiency = twin.wheel_slip.omega_efficiency;
                }
                _ => {}
            }
        }
        m
    }

    /// Checks every field; the error names the first bad one (relative to this struct).
    pub fn validate(&self) -> Result<(), SettingsError> {
        nonnegative_finite("tau_v_s", self.tau_v_s)?;
        nonnegative_finite("tau_omega_s", self.tau_omega_s)?;
        positive_finite("omega_gain", self.omega_gain)?;
        finite("yaw_bias_rad_s", self.yaw_bias_rad_s)?;
        finite("omega_per_v_rad_m", self.omega_per_v_rad_m)?;
        if !(self.speed_slip_s_m.is_finite() && self.speed_slip_s_m.abs() <= 1.0) {
            return Err(SettingsError::new(
                "speed_slip_s_m",
                format!("must be in [-1, 1], found {}", self.speed_slip_s_m),
            ));
        }
        finite("force_x_n", self.force_x_n)?;
        finite("force_y_n", self.force_y_n)?;
        positive_finite("mass_kg", self.mass_kg)?;
        nonnegative_finite("force_creep_m_s_n", self.force_creep_m_s_n)?;
        nonnegative_finite("force_turn_creep_s_rad", self.force_turn_creep_s_rad)?;
        nonnegative_finite("force_lateral_creep_m_s_n", self.force_lateral_creep_m_s_n)?;
        if !(self.lateral_slip_s.is_finite() && self.lateral_slip_s.abs() <= 1.0) {
            return Err(SettingsError::new(
                "lateral_slip_s",
                format!("must be in [-1, 1], found {}", self.lateral_slip_s),
            ));
        }
        // The twin's own bounds on the efficiencies (the same field names).
        crate::twin::TwinEffect::validate(
            &crate::twin::effects::WheelSlip {
                v_efficiency: self.v_efficiency,
                omega_efficiency: self.omega_efficiency,
            },
            1.0,
        )?;
        if let Some(t) = self.terms.iter().find(|t| !t.coefficient.is_finite()) {
            return Err(SettingsError::new(
                "terms",
                format!("{} has coefficient {}", t.name(), t.coefficient),
            ));
        }
        if !(self.delay_s.is_finite() && (0.0..=2.0).contains(&self.delay_s)) {
            return Err(SettingsError::new(
                "delay_s",
                format!("must be in [0, 2], found {}", self.delay_s),
            ));
        }
        Ok(())
    }

    /// The delay in shooting intervals of `dt_s`: whole intervals and the fraction of the next
    /// one (in [0, 1); a fraction within 1e-9 of an interval boundary is taken as on it, so a
    /// delay of exactly one interval does not split intervals into a zero-length segment).
    pub fn delay_intervals(&self, dt_s: f64) -> (usize, f64) {
        let d = self.delay_s / dt_s;
        let whole = (d + 1e-9).floor();
        let frac = d - whole;
        (whole as usize, if frac > 1e-9 { frac } else { 0.0 })
    }
}

/// `m_k(r) = ∫₀¹ s^k e^{−r s} ds` for k = 0, 1, 2 (r = ∞ gives 0). The upward recursion
/// `m_k = (k m_{k−1} − e^{−r}) / r` cancels for small r, where the series is used instead.
fn exp_moments(r: f64) -> [f64; 3] {
    if r.is_infinite() {
        return [0.0; 3];
    }
    if r < 2.0 {
        // Σ_j (−r)^j / (j! (k + j + 1)); the 30th term is below 2^30/30! ≈ 4e-24.
        let mut m = [0.0; 3];
        let mut term = 1.0; // (−r)^j / j!
        for j in 0..30 {
            for (k, mk) in m.iter_mut().enumerate() {
                *mk += term / (k + j + 1) as f64;
            }
            term *= -r / (j + 1) as f64;
        }
        m
    } else {
        let e = (-r).exp();
        let m0 = (1.0 - e) / r;
        let m1 = (m0 - e) / r;
        let m2 = (2.0 * m1 - e) / r;
        [m0, m1, m2]
    }
}

/// The exact lag over a time `t` with time constant `tau`: the decay `e^{−t/τ}` and the
/// integral of the decaying part, `τ (1 − e^{−t/τ})` (both 0 for τ = 0).
fn lag_factors(t: f64, tau: f64) -> (f64, f64) {
    if tau > 0.0 {
        let r = t / tau;
        ((-r).exp(), t * exp_moments(r)[0])
    } else {
        (0.0, 0.0)
    }
}

/// One substep's quadrature data for a lag with time constant `tau` over `h`: the weights
/// `∫₀ʰ L_i(t) dt / h` (Simpson's) and `∫₀ʰ e^{−t/τ} L_i(t) dt / h` of the quadratic Lagrange
/// basis on t = 0, h/2, h.
struct Quadrature {
    mu: [f64; 3],
}

const SIMPSON: [f64; 3] = [1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0];

impl Quadrature {
    fn new(h: f64, tau: f64) -> Self {
        let r = if tau > 0.0 { h / tau } else { f64::INFINITY };
        let [m0, m1, m2] = exp_moments(r);
        Self {
            mu: [2.0 * m2 - 3.0 * m1 + m0, 4.0 * (m1 - m2), 2.0 * m2 - m1],
        }
    }
}

/// The wheels' speeds a term reads, `v = x₃/η_v`, `w = x₄/η_ω`, at a model state.
struct WheelSpeeds {
    v: f64,
    w: f64,
    ev: f64,
    ew: f64,
    /// The terms' clock τ (constant over the horizon).
    tau: f64,
}

impl WheelSpeeds {
    /// Adds a term's `c·∂f/∂x` to `dx` (through `v = x₃/η_v`, `w = x₄/η_ω`) and its `c·∂f/∂u`
    /// to `du` (none for the lateral terms, which cannot read the command).
    fn add_partials(
        &self,
        t: &crate::twin::effects::Term,
        sin: f64,
        cos: f64,
        dx: &mut [f64; NX],
        du: Option<&mut [f64; NU]>,
    ) {
        use crate::twin::effects::TermFeature as F;
        let (c, v, w) = (t.coefficient, self.v, self.w);
        let (dv, dw) = (c / self.ev, c / self.ew);
        match t.feature {
            F::One => {}
            F::V => dx[3] += dv,
            F::W => dx[4] += dw,
            F::VCmd => {
                if let Some(du) = du {
                    du[0] += c;
                }
            }
            F::WCmd => {
                if let Some(du) = du {
                    du[1] += c;
                }
            }
            F::VW => {
                dx[3] += dv * w;
                dx[4] += dw * v;
            }
            F::AbsV => dx[3] += dv * v.signum(),
            F::SignV => dx[3] += dv / 0.05 * (1.0 - (v / 0.05).tanh().powi(2)),
            F::SinHeading => dx[2] += c * cos,
            F::CosHeading => dx[2] -= c * sin,
            F::Time => {}
            F::VCmdTime => {
                if let Some(du) = du {
                    du[0] += c * self.tau;
                }
            }
            F::WCmdTime => {
                if let Some(du) = du {
                    du[1] += c * self.tau;
                }
            }
        }
    }
}

/// The prediction model with its discretization.
#[derive(Debug, Clone, PartialEq)]
pub struct LagModel {
    params: LagModelParams,
}

impl LagModel {
    /// A model with `params` (validate them first).
    pub fn new(params: LagModelParams) -> Self {
        Self { params }
    }

    /// The parameters.
    pub fn params(&self) -> &LagModelParams {
        &self.params
    }

    /// The actuator target for command `u` at state `x` (the body's: the wheels' target scaled
    /// by wheel slip, then the force's creep), its Jacobian `∂a/∂u` and `∂a/∂x`.
    pub fn target(&self, x: &State, u: &Input) -> (Input, [[f64; NU]; NU], [[f64; NX]; NU]) {
        use crate::twin::effects::TermChannel;
        let p = &self.params;
        let (ev, ew) = (p.v_efficiency, p.omega_efficiency);
        let (v, w) = (x[3] / ev, x[4] / ew);
        let mut a = [
            u[0] * (1.0 - p.speed_slip_s_m * u[0].abs()),
            p.omega_gain * u[1] + p.yaw_bias_rad_s + p.omega_per_v_rad_m * u[0],
        ];
        let mut da = [
            [1.0 - 2.0 * p.speed_slip_s_m * u[0].abs(), 0.0],
            [p.omega_per_v_rad_m, p.omega_gain],
        ];
        let mut dx = [[0.0; NX]; NU];
        let (sin, cos) = x[2].sin_cos();
        let forced = p.force_x_n != 0.0 || p.force_y_n != 0.0;
        if forced && p.tau_v_s > 0.0 {
            let k = p.tau_v_s / p.mass_kg;
            a[0] += k * (p.force_x_n * cos + p.force_y_n * sin);
            dx[0][2] += k * (-p.force_x_n * sin + p.force_y_n * cos);
        }
        let ui = crate::twin::TwinInput::new(u[0], u[1]);
        let tau = p.terms_tau_s;
        let wheels = WheelSpeeds { v, w, ev, ew, tau };
        for t in &p.terms {
            let r = match t.channel {
                TermChannel::V => 0,
                TermChannel::W => 1,
                TermChannel::Vy => continue,
            };
            a[r] += t.coefficient * t.feature.value(v, w, x[2], &ui, tau);
            wheels.add_partials(t, sin, cos, &mut dx[r], Some(&mut da[r]));
        }
        for (r, eta) in [(0, ev), (1, ew)] {
            a[r] *= eta;
            da[r].iter_mut().for_each(|d| *d *= eta);
            dx[r].iter_mut().for_each(|d| *d *= eta);
        }
        if forced && p.force_creep_m_s_n > 0.0 {
            // The twin's creep is in the odometry's forward speed (its body stage); here it
            // shifts the target, which the measured speed the NMPC starts from already holds.
            let turn = 1.0 + p.force_turn_creep_s_rad * w.abs();
            let along = p.force_x_n * cos + p.force_y_n * sin;
            let across = -p.force_x_n * sin + p.force_y_n * cos;
            a[0] += p.force_creep_m_s_n * turn * along;
            dx[0][2] += p.force_creep_m_s_n * turn * across;
            dx[0][4] += p.force_creep_m_s_n * p.force_turn_creep_s_rad * w.signum() * along / ew;
        }
        (a, da, dx)
    }

    /// The lateral velocity at state `x` and its derivative with respect to `x` (module docs).
    fn lateral(&self, x: &State) -> (f64, [f64; NX]) {
        use crate::twin::effects::TermChannel;
        let p = &self.params;
        let creeps =
            (p.force_x_n != 0.0 || p.force_y_n != 0.0) && p.force_lateral_creep_m_s_n > 0.0;
        if p.lateral_slip_s == 0.0
            && !creeps
            && p.terms.iter().all(|t| t.channel != TermChannel::Vy)
        {
            // No lateral effect: spare the NMPC's substeps the trigonometry.
            return (0.0, [0.0; NX]);
        }
        let (ev, ew) = (p.v_efficiency, p.omega_efficiency);
        let (v, w) = (x[3] / ev, x[4] / ew);
        let (sin, cos) = x[2].sin_cos();
        let mut vy = p.lateral_slip_s * v * w;
        let mut d = [0.0; NX];
        d[3] = p.lateral_slip_s * w / ev;
        d[4] = p.lateral_slip_s * v / ew;
        let tau = p.terms_tau_s;
        let wheels = WheelSpeeds { v, w, ev, ew, tau };
        let none = crate::twin::TwinInput::default();
        for t in p.terms.iter().filter(|t| t.channel == TermChannel::Vy) {
            vy += t.coefficient * t.feature.value(v, w, x[2], &none, tau);
            wheels.add_partials(t, sin, cos, &mut d, None);
        }
        vy *= ev;
        d.iter_mut().for_each(|d| *d *= ev);
        if creeps {
            let turn = 1.0 + p.force_turn_creep_s_rad * w.abs();
            let along = p.force_x_n * cos + p.force_y_n * sin;
            let across = -p.force_x_n * sin + p.force_y_n * cos;
            let c = p.force_lateral_creep_m_s_n;
            vy += c * turn * across;
            d[2] -= c * turn * along;
            d[4] += c * p.force_turn_creep_s_rad * w.signum() * across / ew;
        }
        (vy, d)
    }

    /// One substep of length `h` toward target `a`: the new state and its Jacobian with
    /// respect to `(x, a)`.
    fn substep(&self, x: &State, a: &Input, h: f64) -> (State, Jacobian) {
        let p = &self.params;
        let (ev, _) = lag_factors(h, p.tau_v_s);
        let qv = Quadrature::new(h, p.tau_v_s);
        // The lateral velocity, held over the substep: ∫ v_y (−sin θ, cos θ) dt by Simpson's.
        let (vy, dvy) = self.lateral(x);
        let (mut sin_sum, mut cos_sum) = (0.0, 0.0);
        let (dv0, dw0) = (x[3] - a[0], x[4] - a[1]);
        let mut j = [[0.0; NX + NU]; NX];
        let (mut px, mut py) = (x[0], x[1]);
        j[0][0] = 1.0;
        j[1][1] = 1.0;
        let mut theta_h = x[2];
        let mut phi_h = 0.0;
        for (i, t) in [0.0, 0.5 * h, h].into_iter().enumerate() {
            let (_, phi) = lag_factors(t, p.tau_omega_s);
            let theta = x[2] + a[1] * t + dw0 * phi;
            let (s, c) = theta.sin_cos();
            // W = ∫ v L_i: linear in v₀ and a_v.
            let w = h * (a[0] * SIMPSON[i] + dv0 * qv.mu[i]);
            let (dw_dv0, dw_dav) = (h * qv.mu[i], h * (SIMPSON[i] - qv.mu[i]));
            // ∂θ_i / ∂(θ₀, ω₀, a_ω).
            let dth = [1.0, phi, t - phi];
            let hs = h * SIMPSON[i];
            px += w * c - vy * hs * s;
            py += w * s + vy * hs * c;
            (sin_sum, cos_sum) = (sin_sum + hs * s, cos_sum + hs * c);
            for (col, d) in [(2, dth[0]), (4, dth[1]), (NX + 1, dth[2])] {
                j[0][col] -= (w * s + vy * hs * c) * d;
                j[1][col] += (w * c - vy * hs * s) * d;
            }
            j[0][3] += dw_dv0 * c;
            j[1][3] += dw_dv0 * s;
            j[0][NX] += dw_dav * c;
            j[1][NX] += dw_dav * s;
            if i == 2 {
                theta_h = theta;
                phi_h = phi;
            }
        }
        for (k, d) in dvy.iter().enumerate() {
            j[0][k] -= sin_sum * d;
            j[1][k] += cos_sum * d;
        }
        let (ew, _) = lag_factors(h, p.tau_omega_s);
        j[2][2] = 1.0;
        j[2][4] = phi_h;
        j[2][NX + 1] = h - phi_h;
        j[3][3] = ev;
        j[3][NX] = 1.0 - ev;
        j[4][4] = ew;
        j[4][NX + 1] = 1.0 - ew;
        let next = [px, py, theta_h, a[0] + dv0 * ev, a[1] + dw0 * ew];
        (next, j)
    }

    /// `x(t + dt)` from `x(t)` under the command `u` held from t (no delay: the command acts at
    /// once), by `substeps` substeps.
    pub fn step(&self, x: &State, u: &Input, dt_s: f64, substeps: usize) -> State {
        self.step_with_jacobian(x, u, dt_s, substeps).0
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
        // S = ∂x/∂(x₀, u), starting at [I | 0]. Each substep's target a(x, u) is held over it:
        // ∂x⁺/∂(x₀, u) = J_x S + J_a (A_x S + A_u [0 | I]).
        let mut s = [[0.0; NX + NU]; NX];
        for (i, row) in s.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        for _ in 0..n {
            let (a, da, dx) = self.target(&x, u);
            let mut m = [[0.0; NX + NU]; NU];
            for (r, row) in m.iter_mut().enumerate() {
                for (c, out) in row.iter_mut().enumerate() {
                    let mut acc = if c >= NX { da[r][c - NX] } else { 0.0 };
                    for (k, dxk) in dx[r].iter().enumerate() {
                        acc += dxk * s[k][c];
                    }
                    *out = acc;
                }
            }
            let (next, j) = self.substep(&x, &a, h);
            let mut ns = [[0.0; NX + NU]; NX];
            for r in 0..NX {
                for c in 0..NX + NU {
                    let mut acc = j[r][NX] * m[0][c] + j[r][NX + 1] * m[1][c];
                    for k in 0..NX {
                        acc += j[r][k] * s[k][c];
                    }
                    ns[r][c] = acc;
                }
            }
            x = next;
            s = ns;
        }
        (x, s)
    }

    /// One shooting interval of `dt_s` under a transport delay: the older command `u_old`
    /// drives its first `lead_s` (the part of the delay not a whole number of intervals), `u_new`
    /// the rest; each part gets its share of `substeps` (at least one). Returns the state and
    /// the Jacobian with respect to `(x, u_new, u_old)` (the `u_old` columns are 0 when
    /// `lead_s` is 0).
    pub fn interval(
        &self,
        x: &State,
        u_new: &Input,
        u_old: &Input,
        lead_s: f64,
        dt_s: f64,
        substeps: usize,
    ) -> (State, IntervalJacobian) {
        let share = |len: f64| ((substeps as f64 * len / dt_s).ceil() as usize).max(1);
        let mut out = [[0.0; NX + 2 * NU]; NX];
        if lead_s <= 0.0 {
            let (x1, j) = self.step_with_jacobian(x, u_new, dt_s, substeps);
            for (o, r) in out.iter_mut().zip(&j) {
                o[..NX + NU].copy_from_slice(r);
            }
            return (x1, out);
        }
        let rest = dt_s - lead_s;
        let (xm, j1) = self.step_with_jacobian(x, u_old, lead_s, share(lead_s));
        let (x1, j2) = self.step_with_jacobian(&xm, u_new, rest, share(rest));
        // ∂x₁/∂(x, u_old) = ∂x₁/∂x_m · ∂x_m/∂(x, u_old); u_new acts only in the second part.
        for (o, r2) in out.iter_mut().zip(&j2) {
            o[NX..NX + NU].copy_from_slice(&r2[NX..]);
            for c in 0..NX + NU {
                let acc: f64 = j1.iter().zip(r2).map(|(r1, a)| a * r1[c]).sum();
                o[if c < NX { c } else { c + NU }] = acc;
            }
        }
        (x1, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::effects::{Term, TermChannel, TermFeature};

    fn term(channel: TermChannel, feature: TermFeature, coefficient: f64) -> Term {
        Term {
            channel,
            feature,
            coefficient,
            ci95: None,
        }
    }

    /// Central differences of `f` against the Jacobian `j` (columns: the perturbed vector).
    fn check_jacobian<const C: usize>(
        f: impl Fn(&[f64; C]) -> State,
        at: &[f64; C],
        j: &[[f64; C]; NX],
        tol: f64,
    ) {
        let eps = 1e-6;
        for c in 0..C {
            let (mut p, mut m) = (*at, *at);
            p[c] += eps;
            m[c] -= eps;
            let (fp, fm) = (f(&p), f(&m));
            for r in 0..NX {
                let fd = (fp[r] - fm[r]) / (2.0 * eps);
                assert!(
                    (fd - j[r][c]).abs() < tol,
                    "J[{r}][{c}] {} vs {fd}",
                    j[r][c]
                );
            }
        }
    }

    fn split(z: &[f64; NX + NU]) -> (State, Input) {
        (
            std::array::from_fn(|i| z[i]),
            std::array::from_fn(|i| z[NX + i]),
        )
    }

    #[test]
    fn a_clock_term_is_predicted_as_it_was_at_the_recordings_end() {
        use crate::twin::effects::ResidualTerms;
        use crate::twin::{EffectName, TwinParams};
        // A sag of 0.25 % of the command per second over a 120 s recording: 70 % at its end.
        let mut twin = TwinParams {
            effects: vec![EffectName::ResidualTerms],
            ..TwinParams::default()
        };
        twin.residual_terms = ResidualTerms {
            terms: vec![term(TermChannel::V, TermFeature::VCmdTime, -0.0025)],
            time_span_s: 120.0,
            clock_s: None,
        };
        let m = LagModelParams::from_twin(&twin);
        assert_eq!(m.terms_tau_s, 120.0);
        let (a, da, _) = LagModel::new(m).target(&[0.0; NX], &[1.0, 0.0]);
        assert!((a[0] - 0.7).abs() < 1e-12, "{a:?}");
        assert!((da[0][0] - 0.7).abs() < 1e-12, "{da:?}");
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let models = [
            LagModelParams {
                omega_gain: 0.8,
                ..LagModelParams::default()
            },
            // Every effect, a stiff yaw lag (h/τ ≈ 8.7) and an ideal speed axis.
            LagModelParams {
                tau_v_s: 0.0,
                tau_omega_s: 0.0115,
                omega_gain: 0.447,
                yaw_bias_rad_s: 0.05,
                omega_per_v_rad_m: -0.2,
                speed_slip_s_m: 0.15,
                delay_s: 0.0,
                ..LagModelParams::default()
            },
            // A side slope and discovered terms: targets that depend on the state.
            LagModelParams {
                tau_v_s: 0.1,
                tau_omega_s: 0.05,
                force_x_n: -3.0,
                force_y_n: 8.0,
                force_creep_m_s_n: 0.002,
                force_turn_creep_s_rad: 4.0,
                terms: vec![
                    term(TermChannel::V, TermFeature::SinHeading, 0.05),
                    term(TermChannel::W, TermFeature::CosHeading, -0.1),
                    term(TermChannel::W, TermFeature::VW, 0.2),
                    term(TermChannel::V, TermFeature::WCmd, 0.03),
                    term(TermChannel::V, TermFeature::SignV, 0.01),
                    // A sag recorded over 120 s, predicted as it was at the end.
                    term(TermChannel::V, TermFeature::VCmdTime, -0.002),
                    term(TermChannel::W, TermFeature::WCmdTime, -0.0015),
                    term(TermChannel::W, TermFeature::Time, 0.0001),
                ],
                terms_tau_s: 120.0,
                ..LagModelParams::default()
            },
            // Wheel slip, lateral slip, a sideways creep and lateral terms: a lateral velocity
            // that depends on the state.
            LagModelParams {
                tau_v_s: 0.08,
                tau_omega_s: 0.04,
                force_x_n: 4.0,
                force_y_n: -6.0,
                force_creep_m_s_n: 0.003,
                force_lateral_creep_m_s_n: 0.004,
                force_turn_creep_s_rad: 3.0,
                lateral_slip_s: -0.05,
                v_efficiency: 0.85,
                omega_efficiency: 0.9,
                terms: vec![
                    term(TermChannel::Vy, TermFeature::W, 0.146),
                    term(TermChannel::Vy, TermFeature::VW, -0.1),
                    term(TermChannel::Vy, TermFeature::CosHeading, 0.02),
                    term(TermChannel::V, TermFeature::V, 0.05),
                    term(TermChannel::W, TermFeature::AbsV, -0.04),
                ],
                ..LagModelParams::default()
            },
            // A lag much longer than the step (the series branch of the moments).
            LagModelParams {
                tau_v_s: 3.0,
                tau_omega_s: 0.5,
                ..LagModelParams::default()
            },
        ];
        for p in models {
            let m = LagModel::new(p);
            let z = [0.3, -1.0, 0.7, 0.5, -0.4, 0.9, 1.2];
            let (x, u) = split(&z);
            let (_, j) = m.step_with_jacobian(&x, &u, 0.2, 2);
            let f = |z: &[f64; NX + NU]| {
                let (x, u) = split(z);
                m.step(&x, &u, 0.2, 2)
            };
            check_jacobian(f, &z, &j, 1e-7);
        }
    }

    #[test]
    fn delayed_interval_jacobian_matches_central_differences() {
        let m = LagModel::new(LagModelParams {
            tau_omega_s: 0.05,
            omega_per_v_rad_m: 0.3,
            ..LagModelParams::default()
        });
        let z = [0.3, -1.0, 0.7, 0.5, -0.4, 0.9, 1.2, 0.2, -0.6];
        let at = |z: &[f64; NX + 2 * NU]| {
            let x: State = std::array::from_fn(|i| z[i]);
            let (un, uo) = ([z[5], z[6]], [z[7], z[8]]);
            m.interval(&x, &un, &uo, 0.07, 0.2, 2)
        };
        let (_, j) = at(&z);
        check_jacobian(|z| at(z).0, &z, &j, 1e-7);
        // No lead: the older command has no effect, the map is the plain step.
        let x: State = std::array::from_fn(|i| z[i]);
        let (x1, j0) = m.interval(&x, &[0.9, 1.2], &[5.0, 5.0], 0.0, 0.2, 2);
        assert_eq!(x1, m.step(&x, &[0.9, 1.2], 0.2, 2));
        assert!(j0.iter().all(|r| r[NX + NU..] == [0.0; NU]));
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

    #[test]
    fn a_lag_far_shorter_than_the_step_is_stable_and_exact() {
        // The lag sysid measured on a MuJoCo skid-steer; RK4 with h = 0.1 s diverged on it.
        let p = LagModelParams {
            tau_v_s: 0.023,
            tau_omega_s: 0.0115,
            omega_gain: 0.447,
            ..LagModelParams::default()
        };
        let m = LagModel::new(p.clone());
        let mut x = [0.0, 0.0, 0.0, 0.0, 2.0];
        let mut prev_w = x[4];
        for k in 1..=20 {
            x = m.step(&x, &[0.5, 1.0], 0.2, 2);
            // Monotone toward the target, never past it.
            assert!(x[4] <= prev_w && x[4] >= 0.447 - 1e-12, "step {k}: {x:?}");
            prev_w = x[4];
            // The exact solution at t = 0.2 k.
            let t = 0.2 * k as f64;
            let v = 0.5 * (1.0 - (-t / 0.023f64).exp());
            let w = 0.447 + (2.0 - 0.447) * (-t / 0.0115f64).exp();
            assert!((x[3] - v).abs() < 1e-12 && (x[4] - w).abs() < 1e-12);
            let th = 0.447 * t + (2.0 - 0.447) * 0.0115 * (1.0 - (-t / 0.0115f64).exp());
            assert!((x[2] - th).abs() < 1e-12, "θ {} vs {th}", x[2]);
        }
        // τ → 0 is continuous: a τ of 1e-9 s predicts what τ = 0 does.
        let ideal = LagModel::new(LagModelParams {
            tau_v_s: 0.0,
            tau_omega_s: 0.0,
            ..p.clone()
        });
        let tiny = LagModel::new(LagModelParams {
            tau_v_s: 1e-9,
            tau_omega_s: 1e-9,
            ..p
        });
        let x0 = [0.0, 0.0, 0.3, 0.2, -1.0];
        let (a, b) = (
            ideal.step(&x0, &[0.6, 1.0], 0.2, 2),
            tiny.step(&x0, &[0.6, 1.0], 0.2, 2),
        );
        assert!(
            a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-8),
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn an_ideal_actuator_drives_the_exact_arc() {
        let m = LagModel::new(LagModelParams {
            tau_v_s: 0.0,
            tau_omega_s: 0.0,
            ..LagModelParams::default()
        });
        let (v, w, th0) = (0.6, 0.8, 0.3);
        let mut x = [1.0, -2.0, th0, 0.0, 0.0];
        for _ in 0..25 {
            x = m.step(&x, &[v, w], 0.2, 2);
        }
        let t = 5.0;
        let ex = 1.0 + v / w * ((th0 + w * t).sin() - th0.sin());
        let ey = -2.0 - v / w * ((th0 + w * t).cos() - th0.cos());
        // Simpson's rule on a 0.1 s substep: error ∝ (ω h)⁴.
        assert!(
            (x[0] - ex).abs() < 1e-5 && (x[1] - ey).abs() < 1e-5,
            "{x:?}"
        );
        assert!((x[2] - (th0 + w * t)).abs() < 1e-12);
    }

    #[test]
    fn the_command_map_composes_the_twins_effects_in_chain_order() {
        use crate::twin::{EffectName, TwinParams};
        let mut twin = TwinParams {
            effects: vec![
                EffectName::TransportDelay,
                EffectName::YawBias,
                EffectName::OmegaGain,
                EffectName::LrAsymmetry,
                EffectName::SpeedSlip,
                EffectName::Deadband,
            ],
            ..TwinParams::default()
        };
        twin.transport_delay.delay_s = 0.13;
        twin.yaw_bias.bias_rad_s = 0.1;
        twin.omega_gain.gain = 0.5;
        twin.lr_asymmetry.omega_per_v_rad_m = 0.2;
        twin.speed_slip.k_s_m = 0.1;
        let p = LagModelParams::from_twin(&twin);
        // The gain comes after the bias, so it scales it; no lag in the chain: τ = 0.
        assert_eq!((p.tau_v_s, p.tau_omega_s), (0.0, 0.0));
        assert_eq!((p.omega_gain, p.yaw_bias_rad_s), (0.5, 0.05));
        assert_eq!(
            (p.omega_per_v_rad_m, p.speed_slip_s_m, p.delay_s),
            (0.2, 0.1, 0.13)
        );
        assert_eq!(p.validate(), Ok(()));
        // The model's target is the twin's command stage (the deadband is 0 wide here).
        let u = [0.8, -0.7];
        let (a, _, _) = LagModel::new(p).target(&[0.0; NX], &u);
        let mut effects = twin.build_effects().expect("valid");
        let s = crate::twin::TwinState::default();
        let mut t = crate::twin::TwinInput::new(u[0], u[1]);
        for e in &mut effects {
            t = crate::twin::TwinEffect::command(e, t, &s, 0.02);
        }
        // The delay line answers with the first command at once (it has no older one).
        assert!((a[0] - t.v_m_s).abs() < 1e-12 && (a[1] - t.omega_rad_s).abs() < 1e-12);
    }

    #[test]
    fn delay_intervals_split_whole_and_fractional_parts() {
        let p = |d: f64| LagModelParams {
            delay_s: d,
            ..LagModelParams::default()
        };
        assert_eq!(p(0.0).delay_intervals(0.2), (0, 0.0));
        assert_eq!(p(0.2).delay_intervals(0.2), (1, 0.0));
        assert_eq!(p(0.6).delay_intervals(0.2), (3, 0.0));
        let (n, f) = p(0.3).delay_intervals(0.2);
        assert!(n == 1 && (f - 0.5).abs() < 1e-12);
        let (n, f) = p(0.1).delay_intervals(0.2);
        assert!(n == 0 && (f - 0.5).abs() < 1e-12);
    }

    #[test]
    fn moments_agree_across_the_series_boundary() {
        let (a, b) = (exp_moments(2.0 - 1e-12), exp_moments(2.0));
        assert!(
            a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-12),
            "{a:?} {b:?}"
        );
        assert_eq!(exp_moments(0.0), [1.0, 0.5, 1.0 / 3.0]);
    }
}
