//! Residual terms: what `phantom sysid`'s discovery added beyond its candidate library.
//!
//! Each term adds `c·f(u, s)` to one measured channel: to the forward-speed or yaw-rate target
//! (command stage: after the lag the achieved velocity moves by `c·f` in steady state, the
//! units of the velocity residual sysid regressed on), or to the lateral body velocity (body
//! stage: it moves the pose, as a lateral slip does). `f` is one of a fixed vocabulary of
//! signals a bag holds ([`Feature`]); the command features read the target reaching this
//! effect (the command after the effects listed before it).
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
}

impl Feature {
    /// Every feature, in this order.
    pub const ALL: [Feature; 10] = [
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
    ];

    /// Whether it reads the command (not available to the lateral, body-stage channel).
    pub fn reads_command(self) -> bool {
        matches!(self, Feature::VCmd | Feature::WCmd)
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
        }
    }

    /// Its value at forward speed `v`, yaw rate `w`, heading `theta` and command `u`.
    #[inline]
    pub fn value(self, v: f64, w: f64, theta: f64, u: &TwinInput) -> f64 {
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
}

/// Most terms in one effect (sysid adds at most this many).
pub const MAX_TERMS: usize = 8;

impl ResidualTerms {
    fn sum(&self, channel: Channel, s: &TwinState, u: &TwinInput) -> f64 {
        self.terms
            .iter()
            .filter(|t| t.channel == channel)
            .map(|t| t.coefficient * t.feature.value(s.v_m_s, s.omega_rad_s, s.theta_rad, u))
            .sum()
    }
}

impl TwinEffect for ResidualTerms {
    fn command(&mut self, t: TwinInput, s: &TwinState, _dt_s: f64) -> TwinInput {
        TwinInput {
            v_m_s: t.v_m_s + self.sum(Channel::V, s, &t),
            omega_rad_s: t.omega_rad_s + self.sum(Channel::W, s, &t),
        }
    }

    #[inline]
    fn body(&self, b: BodyVelocity, s: &TwinState) -> BodyVelocity {
        BodyVelocity {
            vy_m_s: b.vy_m_s + self.sum(Channel::Vy, s, &TwinInput::default()),
            ..b
        }
    }

    fn validate(&self, _dt_s: f64) -> Result<(), SettingsError> {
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
}
