//! The robot both training stages drive: the twin with one episode's domain randomization
//! (thesis §2.3), stepped as the robot's control loop steps it. Stage II's [`super::Env`] owns
//! one per environment and Stage I's twin mode ([`crate::stage1::twin`]) one per agent, so one
//! task params file's [`EpisodeRandomization`] randomizes both stages alike.
//!
//! Per episode ([`RandomizedTwin::redraw`]), from the base twin (the default one, or a
//! calibrated one from `--twin`, `crate::twin_file`): every parameter with an `uncertainty`
//! range uniformly within it (what `phantom sysid` could not pin down, or the span of several
//! terrains), then the wheel-slip efficiencies and the constant external force. The twin
//! advances one [`TWIN_DT_S`] substep at a time with its footprint checked against the field;
//! once per control period ([`CONTROL_DT_S`]) a yaw-rate kick may hit it. Every draw comes from
//! the RNG passed in, so the stream fixes the episode.
use phantom_core::twin::{
    Effect, EffectName, Twin, TwinInput, TwinParams, TwinSnapshot, TwinState,
};
use phantom_core::world::{Field, Footprint, Pose2};
use rand::RngExt;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use phantom_core::twin::effects::TransportDelay;

use super::settings::{draw, EpisodeRandomization, TRACK_WIDTH_M};
use super::{CONTROL_DT_S, TWIN_DT_S};
use crate::error::SimError;

/// Twin substeps in one control period.
pub fn substeps_per_period() -> usize {
    (CONTROL_DT_S / TWIN_DT_S).round() as usize
}

/// A twin drawn per episode from a base with [`EpisodeRandomization`], and its footprint.
#[derive(Debug, Clone)]
pub struct RandomizedTwin {
    base: TwinParams,
    /// What the episode was drawn with (its impulses are rolled with it).
    randomization: EpisodeRandomization,
    twin: Twin,
    /// The params `twin` was drawn as.
    drawn: TwinParams,
    footprint: Footprint,
    /// Substeps of the current control period already taken.
    in_period: usize,
}

/// What a [`RandomizedTwin`]'s continuation depends on, for a checkpoint: the drawn twin with
/// its state and effects, the randomization its impulses are rolled with, and where in its
/// control period it is. Not the base, which only the next draws read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RandomizedTwinSnapshot {
    twin: TwinSnapshot,
    /// The params it was drawn as.
    #[serde(default)]
    drawn: TwinParams,
    randomization: EpisodeRandomization,
    in_period: usize,
}

/// Puts `effect` in the chain if it is not there: a lag before an acceleration limit (so the
/// limit clamps the lag's rate), anything else last.
fn ensure(p: &mut TwinParams, effect: EffectName) {
    if p.effects.contains(&effect) {
        return;
    }
    let limit = p
        .effects
        .iter()
        .position(|e| *e == EffectName::AccelerationLimit);
    match (effect, limit) {
        (EffectName::FirstOrderLag, Some(at)) => p.effects.insert(at, effect),
        _ => p.effects.push(effect),
    }
}

/// `base` with one episode's draw: the parameters with an `uncertainty` interval within it
/// (a calibrated twin: one robot), the robot's dynamics the base does not pin down over
/// `dr`'s ranges (the robots sysid can return), then wheel slip scaling the base's and a
/// world force added to the base's.
fn drawn(base: &TwinParams, dr: &EpisodeRandomization, rng: &mut Pcg64) -> (Twin, TwinParams) {
    let mut p = base.drawn_within_uncertainty(|range| draw(rng, range));
    // A robot parameter is drawn over its range when the range is set and the base leaves
    // the parameter free (no `uncertainty` interval).
    let free = |range: Option<[f64; 2]>, effect: EffectName, field: &str| {
        range.filter(|_| base.uncertainty.get(effect, field).is_none())
    };
    if let Some(r) = free(dr.yaw_gain, EffectName::OmegaGain, "gain") {
        ensure(&mut p, EffectName::OmegaGain);
        p.omega_gain.gain = draw(rng, r);
    }
    let min_tau = p.dt_s / 2.0;
    if let Some(r) = free(dr.lag_tau_s, EffectName::FirstOrderLag, "tau_v_s") {
        ensure(&mut p, EffectName::FirstOrderLag);
        p.first_order_lag.tau_v_s = Some(draw(rng, r)).filter(|t| *t >= min_tau).unwrap_or(0.0);
    }
    if let Some(r) = free(dr.lag_tau_s, EffectName::FirstOrderLag, "tau_omega_s") {
        ensure(&mut p, EffectName::FirstOrderLag);
        p.first_order_lag.tau_omega_s = Some(draw(rng, r)).filter(|t| *t >= min_tau).unwrap_or(0.0);
    }
    if let Some(r) = free(dr.transport_delay_s, EffectName::TransportDelay, "delay_s") {
        ensure(&mut p, EffectName::TransportDelay);
        p.transport_delay = TransportDelay::new(draw(rng, r));
    }
    if let Some(r) = free(
        dr.lr_asymmetry,
        EffectName::LrAsymmetry,
        "omega_per_v_rad_m",
    ) {
        ensure(&mut p, EffectName::LrAsymmetry);
        p.lr_asymmetry.omega_per_v_rad_m = draw(rng, r) / TRACK_WIDTH_M;
    }
    if let Some(r) = free(dr.yaw_bias_rad_s, EffectName::YawBias, "bias_rad_s") {
        ensure(&mut p, EffectName::YawBias);
        p.yaw_bias.bias_rad_s = draw(rng, r);
    }
    ensure(&mut p, EffectName::WheelSlip);
    ensure(&mut p, EffectName::ExternalForce);
    // Around what the base has (a calibrated twin's identified slip and world force; the
    // default twin has none: efficiency 1, force 0).
    p.wheel_slip.v_efficiency *= draw(rng, dr.v_efficiency);
    if let Some(r) = dr.speed_gain {
        p.wheel_slip.v_efficiency *= draw(rng, r);
    }
    p.wheel_slip.omega_efficiency *= draw(rng, dr.omega_efficiency);
    p.external_force.force_x_n += draw(rng, dr.force_x_n);
    p.external_force.force_y_n += draw(rng, dr.force_y_n);
    if let Some(r) = dr.side_slope_deg {
        let slope = draw(rng, r).to_radians();
        let downhill = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let along = p.external_force.mass_kg * GRAVITY_M_S2 * slope.sin();
        p.external_force.force_x_n += along * downhill.cos();
        p.external_force.force_y_n += along * downhill.sin();
    }
    match Twin::new(&p) {
        Ok(twin) => (twin, p),
        Err(_) => (
            Twin::new(base).expect("the base twin params were validated when loaded"),
            base.clone(),
        ),
    }
}

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.806_65;

impl RandomizedTwin {
    /// The first episode's twin drawn from `base` (its effects must be valid), at rest at the
    /// origin.
    pub fn new(base: TwinParams, dr: &EpisodeRandomization, rng: &mut Pcg64) -> Self {
        let (twin, drawn) = drawn(&base, dr, rng);
        Self {
            twin,
            drawn,
            base,
            randomization: dr.clone(),
            footprint: Footprint::default(),
            in_period: 0,
        }
    }

    /// The twin the next draws start from (its effects must be valid).
    pub fn set_base(&mut self, base: &TwinParams) {
        self.base = base.clone();
    }

    /// A new episode's twin drawn with `dr`, at rest at the origin, at the start of a control
    /// period.
    pub fn redraw(&mut self, dr: &EpisodeRandomization, rng: &mut Pcg64) {
        (self.twin, self.drawn) = drawn(&self.base, dr, rng);
        self.randomization.clone_from(dr);
        self.in_period = 0;
    }

    /// The params this episode's twin was drawn as.
    pub fn drawn_params(&self) -> &TwinParams {
        &self.drawn
    }

    /// The state (pose and body velocities).
    pub fn state(&self) -> &TwinState {
        self.twin.state()
    }

    /// Places the twin (a spawn).
    pub fn set_state(&mut self, state: TwinState) {
        self.twin.set_state(state);
    }

    /// The pose in the world.
    pub fn pose(&self) -> Pose2 {
        let s = self.twin.state();
        Pose2 {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
        }
    }

    /// The footprint its collisions are checked with.
    pub fn footprint(&self) -> Footprint {
        self.footprint
    }

    /// One substep of [`TWIN_DT_S`] with `cmd` held; true when the footprint then touches a
    /// stem or obstacle of `field`. The substep that completes a control period ends with its
    /// [impulse roll](Self::roll_impulse).
    pub fn substep(&mut self, cmd: TwinInput, field: Option<&Field>, rng: &mut Pcg64) -> bool {
        self.twin.step(cmd, TWIN_DT_S);
        let collided = field.is_some_and(|f| self.footprint.collides(f.index(), &self.pose()));
        self.in_period += 1;
        if self.in_period == substeps_per_period() {
            self.roll_impulse(rng);
        }
        collided
    }

    /// One control period with `cmd` held: the substeps left of it, up to the first that
    /// collides (true; a period cut short by a collision still ends with its impulse roll).
    pub fn control_period(
        &mut self,
        cmd: TwinInput,
        field: Option<&Field>,
        rng: &mut Pcg64,
    ) -> bool {
        for _ in self.in_period..substeps_per_period() {
            if self.substep(cmd, field, rng) {
                if self.in_period > 0 {
                    self.roll_impulse(rng);
                }
                return true;
            }
        }
        false
    }

    /// The end of a control period: with probability `impulse_probability` a sudden yaw-rate
    /// kick (an impulse torque the actuators then have to recover from).
    fn roll_impulse(&mut self, rng: &mut Pcg64) {
        self.in_period = 0;
        let dr = &self.randomization;
        if rng.random_range(0.0..1.0) < dr.impulse_probability {
            let mut s = *self.twin.state();
            s.omega_rad_s += draw(rng, dr.impulse_yaw_rate_rad_s);
            self.twin.set_state(s);
        }
    }

    /// The running state, for a checkpoint. Refused for an effect whose internal state its
    /// serialization skips (a transport delay's command line): restored, such a twin would
    /// not continue as this one.
    pub fn snapshot(&self) -> Result<RandomizedTwinSnapshot, SimError> {
        let twin = self.twin.snapshot();
        let back = serde_json::to_value(&twin.effects)
            .and_then(serde_json::from_value::<Vec<Effect>>)
            .map_err(|e| SimError::Snapshot(e.to_string()))?;
        if let Some((e, _)) = twin.effects.iter().zip(&back).find(|(e, b)| e != b) {
            return Err(SimError::Snapshot(format!(
                "effect {} has state a snapshot does not hold",
                e.name().as_str()
            )));
        }
        Ok(RandomizedTwinSnapshot {
            twin,
            drawn: self.drawn.clone(),
            randomization: self.randomization.clone(),
            in_period: self.in_period,
        })
    }

    /// Continues from `snapshot` (the base stays this one's).
    pub fn restore(&mut self, snapshot: &RandomizedTwinSnapshot) {
        self.twin.restore(&snapshot.twin);
        self.drawn.clone_from(&snapshot.drawn);
        self.randomization.clone_from(&snapshot.randomization);
        self.in_period = snapshot.in_period;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// No slip, no force, no kicks: nothing to draw.
    fn still() -> EpisodeRandomization {
        EpisodeRandomization {
            v_efficiency: [1.0; 2],
            omega_efficiency: [1.0; 2],
            force_x_n: [0.0; 2],
            force_y_n: [0.0; 2],
            impulse_probability: 0.0,
            ..EpisodeRandomization::default()
        }
    }

    /// The wide randomization reaches every robot parameter it names, over its whole range;
    /// a calibrated twin's interval narrows its parameter to that robot.
    #[test]
    fn wide_draws_span_their_ranges_and_a_calibrated_interval_narrows_one() {
        let dr = EpisodeRandomization::wide();
        let mut rng = Pcg64::seed_from_u64(8);
        let mut base = TwinParams::default();
        let mut r = RandomizedTwin::new(base.clone(), &dr, &mut rng);
        let (mut gains, mut delays, mut forces) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..400 {
            r.redraw(&dr, &mut rng);
            let p = r.drawn_params();
            for e in [
                EffectName::OmegaGain,
                EffectName::FirstOrderLag,
                EffectName::TransportDelay,
                EffectName::LrAsymmetry,
                EffectName::YawBias,
            ] {
                assert!(p.effects.contains(&e), "{e:?} in the chain");
            }
            let lag = p
                .effects
                .iter()
                .position(|e| *e == EffectName::FirstOrderLag);
            let limit = p
                .effects
                .iter()
                .position(|e| *e == EffectName::AccelerationLimit);
            assert!(lag < limit, "the lag before the acceleration limit");
            gains.push(p.omega_gain.gain);
            delays.push(p.transport_delay.delay_s);
            forces.push(p.external_force.force_x_n.hypot(p.external_force.force_y_n));
            assert!(p.lr_asymmetry.omega_per_v_rad_m.abs() <= 0.08 / TRACK_WIDTH_M);
        }
        let span = |v: &[f64]| {
            (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let (lo, hi) = span(&gains);
        assert!(
            lo < 0.25 && hi > 0.95 && lo >= 0.2 && hi <= 1.0,
            "yaw gain {lo}..{hi}"
        );
        let (lo, hi) = span(&delays);
        assert!(lo < 0.01 && hi > 0.14 && hi <= 0.15, "delay {lo}..{hi}");
        // m g sin 8° ≈ 19.8 N on the 14.5 kg robot, plus up to 3√2 N of the force draws.
        let (_, hi) = span(&forces);
        assert!(hi > 15.0 && hi < 19.8 + 4.3, "force up to {hi} N");
        // An identified world force and forward efficiency are randomized around, not
        // replaced.
        let mut slope = TwinParams::default();
        slope.effects.push(EffectName::ExternalForce);
        slope.external_force.force_y_n = 10.0;
        slope.effects.push(EffectName::WheelSlip);
        slope.wheel_slip.v_efficiency = 0.9;
        let calm = EpisodeRandomization {
            force_x_n: [-1.0, 1.0],
            force_y_n: [-1.0, 1.0],
            v_efficiency: [1.0, 1.0],
            ..EpisodeRandomization::default()
        };
        for _ in 0..20 {
            let p = RandomizedTwin::new(slope.clone(), &calm, &mut rng)
                .drawn_params()
                .clone();
            assert!(
                (9.0..=11.0).contains(&p.external_force.force_y_n),
                "{:?}",
                p.external_force
            );
            assert_eq!(p.wheel_slip.v_efficiency, 0.9);
        }
        // A calibrated twin pins its yaw gain: the draws stay within its interval.
        base.uncertainty
            .insert(EffectName::OmegaGain, "gain", [0.35, 0.37]);
        let mut r = RandomizedTwin::new(base, &dr, &mut rng);
        for _ in 0..50 {
            r.redraw(&dr, &mut rng);
            let g = r.drawn_params().omega_gain.gain;
            assert!((0.35..=0.37).contains(&g), "calibrated gain drawn at {g}");
        }
    }

    #[test]
    fn impulses_are_rolled_once_per_control_period_substep_by_substep_or_whole() {
        // Every period kicks: five substeps one at a time land where one period does, with the
        // same draws left in the stream.
        let dr = EpisodeRandomization {
            impulse_probability: 1.0,
            ..EpisodeRandomization::default()
        };
        let cmd = TwinInput::new(0.5, 0.3);
        let mut rng_a = Pcg64::seed_from_u64(3);
        let mut a = RandomizedTwin::new(TwinParams::default(), &dr, &mut rng_a);
        let (mut b, mut rng_b) = (a.clone(), rng_a.clone());
        for _ in 0..4 {
            assert!(!a.control_period(cmd, None, &mut rng_a));
            for _ in 0..substeps_per_period() {
                assert!(!b.substep(cmd, None, &mut rng_b));
            }
        }
        assert_eq!(a.state(), b.state());
        assert_eq!(rng_a.random::<u64>(), rng_b.random::<u64>());
        // Without the kicks, the same twin turns otherwise.
        let calm = EpisodeRandomization {
            impulse_probability: 0.0,
            ..dr.clone()
        };
        let mut rng = Pcg64::seed_from_u64(3);
        let mut c = RandomizedTwin::new(TwinParams::default(), &calm, &mut rng);
        for _ in 0..4 {
            c.control_period(cmd, None, &mut rng);
        }
        assert_ne!(a.state().omega_rad_s, c.state().omega_rad_s);
    }

    #[test]
    fn without_randomization_it_is_the_base_twin_and_snapshots_continue_it() {
        let mut rng = Pcg64::seed_from_u64(1);
        let mut r = RandomizedTwin::new(TwinParams::default(), &still(), &mut rng);
        let mut plain = Twin::new(&TwinParams::default()).expect("default twin");
        let cmd = TwinInput::new(0.8, -0.4);
        for _ in 0..3 {
            r.substep(cmd, None, &mut rng);
            plain.step(cmd, TWIN_DT_S);
        }
        assert_eq!(r.state(), plain.state());
        // Mid-period and kicked every period, through JSON as a checkpoint holds it, into a
        // twin drawn otherwise.
        let kicked = EpisodeRandomization {
            impulse_probability: 1.0,
            ..EpisodeRandomization::default()
        };
        r.redraw(&kicked, &mut rng);
        for _ in 0..3 {
            r.substep(cmd, None, &mut rng);
        }
        let text = serde_json::to_string(&r.snapshot().expect("snapshot")).expect("json");
        let (mut a, mut rng_a) = (r.clone(), rng.clone());
        let mut b = RandomizedTwin::new(TwinParams::default(), &still(), &mut rng);
        b.restore(&serde_json::from_str(&text).expect("snapshot json"));
        let mut rng_b = rng_a.clone();
        for _ in 0..7 {
            a.substep(cmd, None, &mut rng_a);
            b.substep(cmd, None, &mut rng_b);
        }
        assert_eq!(a.state(), b.state());
        // A delay line is held: a delayed twin restored mid-line continues as the original.
        let mut p = TwinParams::default();
        p.effects.push(EffectName::TransportDelay);
        p.transport_delay = TransportDelay::new(0.06);
        let mut d = RandomizedTwin::new(p.clone(), &still(), &mut rng);
        for k in 0..4 {
            d.substep(TwinInput::new(0.2 * k as f64, 0.1), None, &mut rng);
        }
        let text = serde_json::to_string(&d.snapshot().expect("snapshot")).expect("json");
        let mut e = RandomizedTwin::new(p, &still(), &mut rng);
        e.restore(&serde_json::from_str(&text).expect("snapshot json"));
        let mut rng_e = rng.clone();
        for _ in 0..6 {
            d.substep(cmd, None, &mut rng);
            e.substep(cmd, None, &mut rng_e);
        }
        assert_eq!(d.state(), e.state());
    }
}
