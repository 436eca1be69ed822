//! Residual terms: what `phantom sysid`'s discovery added beyond its candidate library.
//!
//! Each term adds `c·f(u, s)` to one measured channel: to the forward-speed or yaw-rate target
//! (command stage: after the lag the achieved velocity moves by `c·f` in steady state, the
//! units of the velocity residual sysid regressed on), or to the lateral body velocity (body
//! stage: it moves the pose, as a lateral slip does). `f` is one of a fixed vocabulary of
//! signals a bag holds ([`Feature`]); the command features read the target reaching this
//! effect (the command after the effects listed before it).
//!
//! **The clock.** The time features read τ, the time since the start of the recording the terms
//! were fitted on, held within that recording's span `[0, time_span_s]`: a parameter that
//! drifted while it was recorded (a battery sagging) is a command term times τ. Sysid's
//! simulation starts the clock at each window's time in its recording; a twin drawn within its
//! uncertainty (Stage II's episodes) at a time drawn within the span. A twin built afresh (the
//! NMPC's prediction, the `twin` node) has no recording to sit in: τ is the span's end, the
//! robot as it was last recorded, and beyond the span nothing is extrapolated.
use serde::{Deserialize, Serialize};

use crate::settings_error::SettingsError;
use crate::twin::{BodyVelocity, TwinEffect, TwinInput, TwinState};

/// The channel a term acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// Forward-speed target, m/s.
    V,
    /// Yaw-rate target, rad/s.
    W,
    /// Lateral body velocity, m/s (+ = left).
    Vy,
}

impl Channel {
    /// Every channel, in the residual's order (v, ω, v_y).
    pub const ALL: [Channel; 3] = [Channel::V, Channel::W, Channel::Vy];

    /// The name as written in YAML and in sysid's residual channels.
    pub fn as_str(self) -> &'static str {
        match self {
            Channel::V => "v",
            Channel::W => "w",
            Channel::Vy => "vy",
        }
    }
}

/// A signal a term multiplies (s: the twin's state; u: the target reaching the effect).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// 1 (a constant offset).
    One,
    /// Forward speed v, m/s.
    V,
    /// Yaw rate ω, rad/s.
    W,
    /// Commanded forward speed, m/s (command stage only).
    VCmd,
    /// Commanded yaw rate, rad/s (command stage only).
    WCmd,
    /// v·ω, m·rad/s².
    VW,
    /// |v|, m/s.
    AbsV,
    /// The direction of travel, `tanh(v / 0.05 m/s)` (a smooth sign).
    SignV,
    /// sin θ of the heading θ in the world frame.
    SinHeading,
    /// cos θ.
    CosHeading,
    /// τ, the time into the recording, s (module docs, "The clock").
    Time,
    /// Commanded forward speed × τ, m (command stage only).
    VCmdTime,
    /// Commanded yaw rate × τ, rad (command stage only).
    WCmdTime,
}

impl Feature {
    /// Every feature, in this order.
    pub const ALL: [Feature; 13] = [
        Feature::One,
        Feature::V,
        Feature::W,
        Feature::VCmd,
        Feature::WCmd,
        Feature::VW,
        Feature::AbsV,
        Feature::SignV,
        Feature::SinHeading,
        Feature::CosHeading,
        Feature::Time,
        Feature::VCmdTime,
        Feature::WCmdTime,
    ];

    /// Whether it reads the command (not available to the lateral, body-stage channel).
    pub fn reads_command(self) -> bool {
        matches!(
            self,
            Feature::VCmd | Feature::WCmd | Feature::VCmdTime | Feature::WCmdTime
        )
    }

    /// Whether it reads the clock τ.
    pub fn reads_clock(self) -> bool {
        matches!(self, Feature::Time | Feature::VCmdTime | Feature::WCmdTime)
    }

    /// The name as written in YAML (`v_cmd`, `sin_heading`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Feature::One => "one",
            Feature::V => "v",
            Feature::W => "w",
            Feature::VCmd => "v_cmd",
            Feature::WCmd => "w_cmd",
            Feature::VW => "v_w",
            Feature::AbsV => "abs_v",
            Feature::SignV => "sign_v",
            Feature::SinHeading => "sin_heading",
            Feature::CosHeading => "cos_heading",
            Feature::Time => "time",
            Feature::VCmdTime => "v_cmd_time",
            Feature::WCmdTime => "w_cmd_time",
        }
    }

    /// Its value at forward speed `v`, yaw rate `w`, heading `theta`, command `u` and clock
    /// `tau` (s).
    #[inline]
    pub fn value(self, v: f64, w: f64, theta: f64, u: &TwinInput, tau: f64) -> f64 {
        match self {
            Feature::One => 1.0,
            Feature::V => v,
            Feature::W => w,
            Feature::VCmd => u.v_m_s,
            Feature::WCmd => u.omega_rad_s,
            Feature::VW => v * w,
            Feature::AbsV => v.abs(),
            Feature::SignV => (v / 0.05).tanh(),
            Feature::SinHeading => theta.sin(),
            Feature::CosHeading => theta.cos(),
            Feature::Time => tau,
            Feature::VCmdTime => u.v_m_s * tau,
            Feature::WCmdTime => u.omega_rad_s * tau,
        }
    }
}

/// One term `coefficient · feature` on `channel`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    /// Where it acts.
    pub channel: Channel,
    /// What it multiplies.
    pub feature: Feature,
    /// Its coefficient, in the channel's unit per the feature's unit; |c| ≤ 10.
    pub coefficient: f64,
    /// Its 95 % interval, when sysid computed one (training draws the coefficient in it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ci95: Option<[f64; 2]>,
}

impl Term {
    /// `channel.feature`, e.g. `v.sin_heading`.
    pub fn name(&self) -> String {
        format!("{}.{}", self.channel.as_str(), self.feature.as_str())
    }
}

/// The sum of the terms on each channel (module docs). Empty: no effect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ResidualTerms {
    /// The terms. Default none.
    pub terms: Vec<Term>,
    /// The span of the recording the time features were fitted on, s (module docs, "The
    /// clock"); 0 when no term reads the clock. Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub time_span_s: f64,
    /// Where the clock is, s, when a simulation set it ([`Self::start_clock_at`]); `None`: the
    /// span's end.
    #[serde(skip)]
    pub clock_s: Option<f64>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Most terms in one effect (sysid adds at most this many).
pub const MAX_TERMS: usize = 8;

impl ResidualTerms {
    /// Puts the clock at `t_s` into the recording (sysid's windows); it then runs with the
    /// twin's steps.
    pub fn start_clock_at(&mut self, t_s: f64) {
        self.clock_s = Some(t_s);
    }

    /// τ: the clock held within the span, or the span's end when no simulation set it.
    pub fn tau(&self) -> f64 {
        self.clock_s
            .unwrap_or(self.time_span_s)
            .clamp(0.0, self.time_span_s)
    }

    fn sum(&self, channel: Channel, s: &TwinState, u: &TwinInput) -> f64 {
        let tau = self.tau();
        self.terms
            .iter()
            .filter(|t| t.channel == channel)
            .map(|t| {
                t.coefficient * t.feature.value(s.v_m_s, s.omega_rad_s, s.theta_rad, u, tau)
            })
            .sum()
    }
}

impl TwinEffect for ResidualTerms {
    fn command(&mut self, t: TwinInput, s: &TwinState, dt_s: f64) -> TwinInput {
        let out = TwinInput {
            v_m_s: t.v_m_s + self.sum(Channel::V, s, &t),
            omega_rad_s: t.omega_rad_s + self.sum(Channel::W, s, &t),
        };
        if let Some(c) = &mut self.clock_s {
            *c += dt_s;
        }
        out
    }

    #[inline]
    fn body(&self, b: BodyVelocity, s: &TwinState) -> BodyVelocity {
        BodyVelocity {
            vy_m_s: b.vy_m_s + self.sum(Channel::Vy, s, &TwinInput::default()),
            ..b
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
        if !(self.time_span_s.is_finite() && self.time_span_s >= 0.0) {
            return Err(SettingsError::new(
                "time_span_s",
                format!("must be finite and >= 0, found {}", self.time_span_s),
            ));
        }
        if let Some(i) = self.terms.iter().position(|t| t.feature.reads_clock()) {
            if self.time_span_s == 0.0 {
                return Err(SettingsError::new(
                    format!("terms[{i}].feature"),
                    format!(
                        "`{}` reads the clock: time_span_s (the recording's span) must be > 0",
                        self.terms[i].feature.as_str()
                    ),
                ));
            }
        }
        if self.terms.len() > MAX_TERMS {
            return Err(SettingsError::new(
                "terms",
                format!("at most {MAX_TERMS} terms, found {}", self.terms.len()),
            ));
        }
        for (i, t) in self.terms.iter().enumerate() {
            if !(t.coefficient.is_finite() && t.coefficient.abs() <= 10.0) {
                return Err(SettingsError::new(
                    format!("terms[{i}].coefficient"),
                    format!("must be finite with |c| <= 10, found {}", t.coefficient),
                ));
            }
            if t.channel == Channel::Vy && t.feature.reads_command() {
                return Err(SettingsError::new(
                    format!("terms[{i}].feature"),
                    format!(
                        "`{}` reads the command, which the lateral (body-stage) channel has not",
                        t.feature.as_str()
                    ),
                ));
            }
            if self.terms[..i]
                .iter()
                .any(|o| o.channel == t.channel && o.feature == t.feature)
            {
                return Err(SettingsError::new(
                    format!("terms[{i}]"),
                    format!("`{}` is listed twice", t.name()),
                ));
            }
            if let Some([lo, hi]) = t.ci95 {
                if !(lo.is_finite() && hi.is_finite() && lo <= t.coefficient && t.coefficient <= hi)
                {
                    return Err(SettingsError::new(
                        format!("terms[{i}].ci95"),
                        format!("[{lo}, {hi}] must be finite and hold {}", t.coefficient),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::twin::{Effect, Twin};

    #[test]
    fn terms_move_the_target_and_the_lateral_velocity() {
        let e = ResidualTerms {
            terms: vec![
                Term {
                    channel: Channel::V,
                    feature: Feature::SinHeading,
                    coefficient: 0.1,
                    ci95: None,
                },
                Term {
                    channel: Channel::Vy,
                    feature: Feature::W,
                    coefficient: 0.2,
                    ci95: Some([0.1, 0.3]),
                },
            ],
            ..ResidualTerms::default()
        };
        assert_eq!(e.validate(0.02), Ok(()));
        let mut twin = Twin::from_effects(vec![Effect::ResidualTerms(e.clone())]);
        twin.set_state(TwinState {
            theta_rad: std::f64::consts::FRAC_PI_2,
            ..TwinState::default()
        });
        // Ideal actuator: v reaches the target 0.5 + 0.1·sin(π/2) in one step.
        let s = twin.step(TwinInput::new(0.5, 0.0), 0.02);
        assert!((s.v_m_s - 0.6).abs() < 1e-12, "{s:?}");
        let b = e.body(
            BodyVelocity {
                vx_m_s: 0.0,
                vy_m_s: 0.0,
                omega_rad_s: 1.0,
            },
            &TwinState {
                omega_rad_s: 1.0,
                ..TwinState::default()
            },
        );
        assert!((b.vy_m_s - 0.2).abs() < 1e-12);
        let bad = ResidualTerms {
            terms: vec![Term {
                channel: Channel::Vy,
                feature: Feature::VCmd,
                coefficient: 0.1,
                ci95: None,
            }],
            ..ResidualTerms::default()
        };
        assert_eq!(
            bad.validate(0.02).map_err(|e| e.field),
            Err("terms[0].feature".into())
        );
        let yaml = serde_norway::to_string(&e).expect("serialises");
        assert!(yaml.contains("feature: sin_heading"), "{yaml}");
        assert_eq!(
            serde_norway::from_str::<ResidualTerms>(&yaml).expect("parses"),
            e
        );
    }

    #[test]
    fn a_time_term_follows_the_clock_within_the_span_and_holds_its_end_otherwise() {
        // A sag: the forward target loses 0.2 % of the command per second over 100 s.
        let sag = ResidualTerms {
            terms: vec![Term {
                channel: Channel::V,
                feature: Feature::VCmdTime,
                coefficient: -0.002,
                ci95: None,
            }],
            time_span_s: 100.0,
            clock_s: None,
        };
        assert_eq!(sag.validate(0.02), Ok(()));
        let target = |e: &mut ResidualTerms| {
            e.command(TwinInput::new(1.0, 0.0), &TwinState::default(), 0.5)
                .v_m_s
        };
        // Afresh: the span's end, 80 % of the command, and it stays there.
        let mut now = sag.clone();
        assert!((target(&mut now) - 0.8).abs() < 1e-12);
        assert!((target(&mut now) - 0.8).abs() < 1e-12);
        // In a recording: from where the clock was put, advancing with the steps.
        let mut run = sag.clone();
        run.start_clock_at(10.0);
        assert!((target(&mut run) - 0.98).abs() < 1e-12);
        assert!((target(&mut run) - 0.979).abs() < 1e-12);
        run.start_clock_at(250.0);
        assert!((target(&mut run) - 0.8).abs() < 1e-12);
        // A clock term with no span is refused, and the span is written only when set.
        let no_span = ResidualTerms {
            time_span_s: 0.0,
            ..sag.clone()
        };
        assert_eq!(
            no_span.validate(0.02).map_err(|e| e.field),
            Err("terms[0].feature".into())
        );
        let yaml = serde_norway::to_string(&sag).expect("serialises");
        assert!(yaml.contains("time_span_s: 100"), "{yaml}");
        assert_eq!(
            serde_norway::from_str::<ResidualTerms>(&yaml).expect("parses"),
            sag
        );
    }
}
