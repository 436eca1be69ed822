//! `residual_terms`: the terms discovery selected ([`crate::sysid::discover`]) → twin
//! `residual_terms`. Not screened with the library (its terms come from the residual); this
//! candidate fits their coefficients in every refit and bootstrap, and says what they likely
//! are.
use super::world_force::world_direction;
use super::{bound, Candidate, Param};
use crate::twin::effects::{TermChannel as Channel, TermFeature as Feature, MAX_TERMS};
use crate::twin::{EffectName, TwinParams};

/// Parameter names of the term slots, in the terms' order.
const SLOTS: [&str; MAX_TERMS] = [
    "terms[0]", "terms[1]", "terms[2]", "terms[3]", "terms[4]", "terms[5]", "terms[6]", "terms[7]",
];

/// `y_c += Σ c_i f_i`.
#[derive(Debug)]
pub struct ResidualTermsCandidate;

impl Candidate for ResidualTermsCandidate {
    fn name(&self) -> &'static str {
        "residual_terms"
    }
    fn effect(&self) -> EffectName {
        EffectName::ResidualTerms
    }
    fn params(&self, p: &TwinParams) -> Vec<Param> {
        (p.residual_terms.terms.iter().zip(SLOTS))
            .map(|(t, name)| Param {
                name,
                bound: bound(-10.0, 10.0, t.coefficient.abs().max(0.01)),
            })
            .collect()
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        p.residual_terms
            .terms
            .iter()
            .map(|t| t.coefficient)
            .collect()
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        for (t, c) in p.residual_terms.terms.iter_mut().zip(x) {
            t.coefficient = *c;
        }
    }
    fn describe(&self, p: &TwinParams) -> Option<String> {
        let lines = describe_terms(p);
        (!lines.is_empty()).then(|| lines.join("; "))
    }
}

/// What the terms of `p.residual_terms` likely are, one phrase per recognised pattern (a pair
/// of heading terms on one channel is read as one world-frame direction).
pub fn describe_terms(p: &TwinParams) -> Vec<String> {
    let terms = &p.residual_terms.terms;
    let coef = |c: Channel, f: Feature| {
        terms
            .iter()
            .find(|t| t.channel == c && t.feature == f)
            .map(|t| t.coefficient)
    };
    let mut out = vec![];
    let mut used: Vec<(Channel, Feature)> = vec![];
    for c in Channel::ALL {
        let (s, k) = (coef(c, Feature::SinHeading), coef(c, Feature::CosHeading));
        if s.is_none() && k.is_none() {
            continue;
        }
        let (s, k) = (s.unwrap_or(0.0), k.unwrap_or(0.0));
        used.extend([(c, Feature::SinHeading), (c, Feature::CosHeading)]);
        let amp = s.hypot(k);
        out.push(match c {
            // Δv = a sin θ + b cos θ = |·| cos(θ − φ): fastest heading toward φ = atan2(a, b).
            Channel::V => format!(
                "forward speed {amp:.3} m/s higher heading toward {} than away from it: a \
                 force fixed in the world along that direction — a side slope falling that way?",
                world_direction(k, s)
            ),
            // v_y = c·(−F_x sin θ + F_y cos θ): F along (−a, b).
            Channel::Vy => format!(
                "a sideways creep of {amp:.3} m/s toward {} whatever the heading: a force fixed \
                 in the world along that direction — a side slope falling that way?",
                world_direction(-s, k)
            ),
            Channel::W => format!(
                "a yaw rate of {amp:.3} rad/s that depends on the heading (largest facing {}): \
                 the robot turning toward a fall line — a slope?",
                world_direction(k, s)
            ),
        });
    }
    for t in terms {
        if used.contains(&(t.channel, t.feature)) {
            continue;
        }
        let c = t.coefficient;
        let what = match (t.channel, t.feature) {
            (Channel::Vy, Feature::W) => format!(
                "a lateral velocity of {c:+.3} m per rad of yaw rate: the odometry frame {:.3} m \
                 {} of the turning centre (a lever arm)?",
                c.abs(),
                if c > 0.0 { "ahead" } else { "behind" }
            ),
            (Channel::Vy, Feature::VW) => {
                format!("a lateral skid of {c:+.3} s·v·ω in turns (a lateral slip)")
            }
            (Channel::Vy, Feature::One) | (Channel::V, Feature::One) => format!(
                "a constant {} offset of {c:+.4} m/s (an odometry bias?)",
                t.channel.as_str()
            ),
            (Channel::W, Feature::One) => {
                format!("a constant yaw-rate offset of {c:+.4} rad/s (a pull to one side)")
            }
            (Channel::W, Feature::V | Feature::VCmd) => {
                format!("a yaw rate of {c:+.3} rad/s per m/s of speed (a left/right asymmetry)")
            }
            (Channel::W, Feature::W | Feature::WCmd) => {
                format!("the yaw rate {:+.1} % off (a yaw gain)", 100.0 * c)
            }
            (Channel::V, Feature::V | Feature::VCmd) => {
                format!(
                    "the forward speed {:+.1} % off (a speed gain or slip)",
                    100.0 * c
                )
            }
            (Channel::V | Channel::W, Feature::VCmdTime | Feature::WCmdTime) => {
                let span = p.residual_terms.time_span_s;
                format!(
                    "the {} {} by {:.2} % of the command per minute while recorded ({:+.1} % \
                     over its {span:.0} s): a parameter drifting — a battery sagging, a ground \
                     getting wetter? The twin holds it as at the recording's end",
                    if t.channel == Channel::V {
                        "forward speed"
                    } else {
                        "yaw rate"
                    },
                    if c < 0.0 { "falling" } else { "rising" },
                    (6000.0 * c).abs(),
                    100.0 * c * span
                )
            }
            (ch, Feature::Time) => format!(
                "a {} offset drifting by {:+.4} per minute while recorded (held at its end)",
                ch.as_str(),
                60.0 * c
            ),
            (ch, f) => format!("{} residual ∝ {} ({c:+.4})", ch.as_str(), f.as_str()),
        };
        out.push(what);
    }
    out
}
