//! The twin model: the effect chain around an RK4 integration of the unicycle.
use super::effect::TwinEffect;
use super::effects::Effect;
use super::params::TwinParams;
use super::state::{BodyVelocity, Rate, TwinInput, TwinState};
use crate::settings_error::SettingsError;
use serde::{Deserialize, Serialize};

/// A robot twin: state plus its effect chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Twin {
    state: TwinState,
    effects: Vec<Effect>,
}

/// Everything a twin's future depends on (state and the effects' internal state, e.g. a delay
/// line): restoring it makes the continuation bit-identical. Serialized, it holds what each
/// effect's serialization holds (a transport delay's command line is skipped).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinSnapshot {
    /// The state.
    pub state: TwinState,
    /// The effect chain with its internal state.
    pub effects: Vec<Effect>,
}

impl Twin {
    /// A twin at rest at the origin with the effects of `params`.
    pub fn new(params: &TwinParams) -> Result<Self, SettingsError> {
        Ok(Self::from_effects(params.build_effects()?))
    }

    /// A twin at rest at the origin with an explicit (already validated) effect chain.
    pub fn from_effects(effects: Vec<Effect>) -> Self {
        Self {
            state: TwinState::default(),
            effects,
        }
    }

    /// The state.
    pub fn state(&self) -> &TwinState {
        &self.state
    }

    /// Sets the state (spawn, reset, or an impulse applied from outside).
    pub fn set_state(&mut self, state: TwinState) {
        self.state = state;
    }

    /// The effect chain.
    pub fn effects(&self) -> &[Effect] {
        &self.effects
    }

    /// Advances by `dt_s` with `cmd` held over the step; returns the new state.
    pub fn step(&mut self, cmd: TwinInput, dt_s: f64) -> TwinState {
        self.state = step_state(self.state, cmd, &mut self.effects, dt_s);
        self.state
    }

    /// A copy of everything the continuation depends on.
    pub fn snapshot(&self) -> TwinSnapshot {
        TwinSnapshot {
            state: self.state,
            effects: self.effects.clone(),
        }
    }

    /// Returns to `snapshot`.
    pub fn restore(&mut self, snapshot: &TwinSnapshot) {
        self.state = snapshot.state;
        self.effects.clone_from(&snapshot.effects);
    }
}

/// One step of the twin as a pure function of the state, for a caller that keeps states apart
/// from their effect chains ([`Twin::step`] is this on its own). Non-finite command components
/// are taken as 0, as the safety filter would publish, so a NaN from a policy cannot poison
/// the state.
#[inline]
pub fn step_state(s0: TwinState, cmd: TwinInput, effects: &mut [Effect], dt_s: f64) -> TwinState {
    let finite_or_zero = |x: f64| if x.is_finite() { x } else { 0.0 };
    let mut target = TwinInput::new(finite_or_zero(cmd.v_m_s), finite_or_zero(cmd.omega_rad_s));
    for e in effects.iter_mut() {
        target = e.command(target, &s0, dt_s);
    }
    let effects: &[Effect] = effects;
    // The ideal actuator: a constant ramp reaching the target at the end of the step.
    let ramp = Rate {
        dv_m_s2: (target.v_m_s - s0.v_m_s) / dt_s,
        domega_rad_s2: (target.omega_rad_s - s0.omega_rad_s) / dt_s,
    };
    let f = |s: &TwinState| -> [f64; 5] {
        let mut r = ramp;
        let mut b = BodyVelocity {
            vx_m_s: s.v_m_s,
            vy_m_s: 0.0,
            omega_rad_s: s.omega_rad_s,
        };
        for e in effects {
            r = e.rate(r, &target, s);
            b = e.body(b, s);
        }
        let (sin, cos) = s.theta_rad.sin_cos();
        [
            b.vx_m_s * cos - b.vy_m_s * sin,
            b.vx_m_s * sin + b.vy_m_s * cos,
            b.omega_rad_s,
            r.dv_m_s2,
            r.domega_rad_s2,
        ]
    };
    let add = |s: &TwinState, k: &[f64; 5], h: f64| TwinState {
        x_m: s.x_m + h * k[0],
        y_m: s.y_m + h * k[1],
        theta_rad: s.theta_rad + h * k[2],
        v_m_s: s.v_m_s + h * k[3],
        omega_rad_s: s.omega_rad_s + h * k[4],
    };
    let k1 = f(&s0);
    let k2 = f(&add(&s0, &k1, 0.5 * dt_s));
    let k3 = f(&add(&s0, &k2, 0.5 * dt_s));
    let k4 = f(&add(&s0, &k3, dt_s));
    let mut k = [0.0; 5];
    for (i, ki) in k.iter_mut().enumerate() {
        *ki = (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0;
    }
    let mut s = add(&s0, &k, dt_s);
    for e in effects {
        e.post(&mut s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::effects::{
        AccelerationLimit, ExternalForce, FirstOrderLag, OmegaGain, VelocityLimit, WheelSlip,
        YawBias,
    };

    fn run(twin: &mut Twin, cmd: TwinInput, dt_s: f64, steps: usize) -> TwinState {
        for _ in 0..steps {
            twin.step(cmd, dt_s);
        }
        *twin.state()
    }

    #[test]
    fn lag_step_response_is_63_percent_at_tau() {
        let lag = FirstOrderLag {
            tau_v_s: 0.25,
            tau_omega_s: 0.4,
        };
        let mut twin = Twin::from_effects(vec![Effect::FirstOrderLag(lag)]);
        let dt = 0.001;
        let s = run(&mut twin, TwinInput::new(1.0, 2.0), dt, 250);
        let expect = 1.0 - (-1.0f64).exp();
        assert!((s.v_m_s - expect).abs() < 1e-9, "v(τ) = {}", s.v_m_s);
        let s = run(&mut twin, TwinInput::new(1.0, 2.0), dt, 150);
        assert!(
            (s.omega_rad_s - 2.0 * expect).abs() < 1e-9,
            "ω(τ) = {}",
            s.omega_rad_s
        );
    }

    #[test]
    fn omega_gain_scales_the_yaw_rate() {
        let mut twin = Twin::from_effects(vec![
            Effect::OmegaGain(OmegaGain { gain: 1.0 / 1.5 }),
            Effect::FirstOrderLag(FirstOrderLag::default()),
        ]);
        let s = run(&mut twin, TwinInput::new(0.5, 1.2), 0.01, 1000);
        assert!((s.omega_rad_s - 0.8).abs() < 1e-9, "{}", s.omega_rad_s);
        assert!((s.v_m_s - 0.5).abs() < 1e-9);
    }

    #[test]
    fn yaw_bias_makes_a_straight_command_turn() {
        let mut twin = Twin::from_effects(vec![Effect::YawBias(YawBias { bias_rad_s: 0.05 })]);
        // Ideal actuator: ω = bias from the end of the first step, θ̇ = bias after.
        twin.step(TwinInput::new(0.6, 0.0), 0.02);
        let theta0 = twin.state().theta_rad;
        let s = run(&mut twin, TwinInput::new(0.6, 0.0), 0.02, 500);
        assert!((s.theta_rad - theta0 - 0.05 * 10.0).abs() < 1e-12);
    }

    #[test]
    fn limits_clamp() {
        let mut twin = Twin::from_effects(vec![
            Effect::VelocityLimit(VelocityLimit::default()),
            Effect::AccelerationLimit(AccelerationLimit {
                a_max_m_s2: 1.0,
                alpha_max_rad_s2: 4.0,
            }),
        ]);
        // Ideal actuator + acceleration limit = a rate limiter: v ramps at exactly 1 m/s².
        let s = run(&mut twin, TwinInput::new(5.0, -20.0), 0.01, 50);
        assert!((s.v_m_s - 0.5).abs() < 1e-12, "{}", s.v_m_s);
        assert!((s.omega_rad_s + 2.0).abs() < 1e-12, "{}", s.omega_rad_s);
        let s = run(&mut twin, TwinInput::new(5.0, -20.0), 0.01, 500);
        assert_eq!((s.v_m_s, s.omega_rad_s), (1.2, -6.0));
        // The limit also holds against a pushing force.
        let mut twin = Twin::from_effects(vec![
            Effect::ExternalForce(ExternalForce {
                force_x_n: 100.0,
                ..ExternalForce::default()
            }),
            Effect::VelocityLimit(VelocityLimit::default()),
        ]);
        let s = run(&mut twin, TwinInput::new(1.2, 0.0), 0.01, 100);
        assert_eq!(s.v_m_s, 1.2);
    }

    #[test]
    fn rk4_constant_turn_matches_the_exact_arc() {
        let mut twin = Twin::from_effects(vec![]);
        let (v, w, th0) = (0.6, 0.8, 0.3);
        twin.set_state(TwinState {
            x_m: 1.0,
            y_m: -2.0,
            theta_rad: th0,
            v_m_s: v,
            omega_rad_s: w,
        });
        let s = run(&mut twin, TwinInput::new(v, w), 0.01, 500);
        let t = 5.0;
        let x = 1.0 + v / w * ((th0 + w * t).sin() - th0.sin());
        let y = -2.0 - v / w * ((th0 + w * t).cos() - th0.cos());
        assert!((s.x_m - x).abs() < 1e-9, "x {} vs {x}", s.x_m);
        assert!((s.y_m - y).abs() < 1e-9, "y {} vs {y}", s.y_m);
        assert!((s.theta_rad - (th0 + w * t)).abs() < 1e-9);
    }

    #[test]
    fn slip_and_force_act_on_the_pose_only_as_documented() {
        let mut twin = Twin::from_effects(vec![Effect::WheelSlip(WheelSlip {
            v_efficiency: 0.8,
            omega_efficiency: 0.5,
        })]);
        twin.set_state(TwinState {
            v_m_s: 1.0,
            omega_rad_s: 0.0,
            ..TwinState::default()
        });
        let s = run(&mut twin, TwinInput::new(1.0, 0.0), 0.01, 100);
        assert!((s.x_m - 0.8).abs() < 1e-12 && s.v_m_s == 1.0);
        // A lateral force (heading 0, force along +y) makes the body creep left.
        let f = ExternalForce {
            force_y_n: 10.0,
            ..ExternalForce::default()
        };
        let mut twin = Twin::from_effects(vec![Effect::ExternalForce(f.clone())]);
        let s = run(&mut twin, TwinInput::new(0.0, 0.0), 0.01, 100);
        assert!((s.y_m - f.lateral_compliance_m_s_n * 10.0).abs() < 1e-12);
        assert!(s.x_m.abs() < 1e-12);
    }

    #[test]
    fn same_inputs_bit_identical_and_snapshot_continues_identically() {
        let params = TwinParams::default();
        let cmds = |i: usize| TwinInput::new((i as f64 * 0.01).sin(), (i as f64 * 0.03).cos());
        let mut a = Twin::new(&params).expect("valid");
        let mut b = Twin::new(&params).expect("valid");
        let mut snap = None;
        let mut tail_a = Vec::new();
        for i in 0..400 {
            let sa = a.step(cmds(i), 0.02);
            let sb = b.step(cmds(i), 0.02);
            assert_eq!(sa, sb);
            if i == 199 {
                snap = Some(a.snapshot());
            }
            if i >= 200 {
                tail_a.push(sa);
            }
        }
        let mut c = Twin::new(&params).expect("valid");
        c.restore(&snap.expect("taken"));
        for (i, expect) in (200..400).zip(&tail_a) {
            assert_eq!(&c.step(cmds(i), 0.02), expect);
        }
    }

    #[test]
    fn non_finite_command_is_zero() {
        let mut twin = Twin::new(&TwinParams::default()).expect("valid");
        let s = run(&mut twin, TwinInput::new(f64::NAN, f64::INFINITY), 0.02, 10);
        assert_eq!(s, TwinState::default());
    }
}
