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

use super::settings::{draw, EpisodeRandomization};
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
    randomization: EpisodeRandomization,
    in_period: usize,
}

/// `base` with one episode's draw.
fn drawn(base: &TwinParams, dr: &EpisodeRandomization, rng: &mut Pcg64) -> Twin {
    let mut p = base.drawn_within_uncertainty(|range| draw(rng, range));
    for effect in [EffectName::WheelSlip, EffectName::ExternalForce] {
        if !p.effects.contains(&effect) {
            p.effects.push(effect);
        }
    }
    p.wheel_slip.v_efficiency = draw(rng, dr.v_efficiency);
    p.wheel_slip.omega_efficiency = draw(rng, dr.omega_efficiency);
    p.external_force.force_x_n = draw(rng, dr.force_x_n);
    p.external_force.force_y_n = draw(rng, dr.force_y_n);
    Twin::new(&p).unwrap_or_else(|_| {
        Twin::new(base).expect("the base twin params were validated when loaded")
    })
}

impl RandomizedTwin {
    /// The first episode's twin drawn from `base` (its effects must be valid), at rest at the
    /// origin.
    pub fn new(base: TwinParams, dr: &EpisodeRandomization, rng: &mut Pcg64) -> Self {
        Self {
            twin: drawn(&base, dr, rng),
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
        self.twin = drawn(&self.base, dr, rng);
        self.randomization.clone_from(dr);
        self.in_period = 0;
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
            randomization: self.randomization.clone(),
            in_period: self.in_period,
        })
    }

    /// Continues from `snapshot` (the base stays this one's).
    pub fn restore(&mut self, snapshot: &RandomizedTwinSnapshot) {
        self.twin.restore(&snapshot.twin);
        self.randomization.clone_from(&snapshot.randomization);
        self.in_period = snapshot.in_period;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_core::twin::effects::TransportDelay;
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
        // A delay line is not held: refused.
        let mut p = TwinParams::default();
        p.effects.push(EffectName::TransportDelay);
        p.transport_delay = TransportDelay::new(0.06);
        let mut d = RandomizedTwin::new(p, &still(), &mut rng);
        d.substep(cmd, None, &mut rng);
        let e = d.snapshot().expect_err("a delay line");
        assert!(e.to_string().contains("transport_delay"), "{e}");
    }
}
