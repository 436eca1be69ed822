//! `world_force`: a constant force fixed in the world frame — a side slope, a tow, wind on the
//! canopy — → twin `external_force`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v̇ += F·(cos θ, sin θ)/m`, `v_x += c_long (1 + k|ω|) F·(cos θ, sin θ)`,
/// `v_y += c_lat (1 + k|ω|) F·(−sin θ, cos θ)` (the twin's
/// [`ExternalForce`](crate::twin::effects::ExternalForce), its mass held). The fit finds the
/// force's world components, and so its direction, and how far the servos and tyres let the
/// body creep along and across its heading under it, more so in a skid turn; evidence:
/// residuals correlated with the heading's sine and cosine.
///
/// The two compliances are fitted apart: tied, a twin's own force (a lateral creep only, as
/// training draws it) is no longer expressible and its pose error stays 2.4× above the fit's.
/// Their freedom is why the candidate needs the heading in the residual first
/// ([`Candidate::evidence`]).
///
/// Velocities alone fix the creep `c·F` and the direction, not the force's size: a stiff servo
/// under a large force creeps as a soft one under a small force. The size reported is the one
/// this model (its mass, the acceleration through the lag) takes.
#[derive(Debug)]
pub struct WorldForce;

impl Candidate for WorldForce {
    fn name(&self) -> &'static str {
        "world_force"
    }
    fn effect(&self) -> EffectName {
        EffectName::ExternalForce
    }
    fn params(&self, _p: &TwinParams) -> Vec<Param> {
        vec![
            Param {
                name: "force_x_n",
                bound: bound(-300.0, 300.0, 1.0),
            },
            Param {
                name: "force_y_n",
                bound: bound(-300.0, 300.0, 1.0),
            },
            Param {
                name: "lateral_compliance_m_s_n",
                bound: bound(0.0, 0.2, 0.002),
            },
            Param {
                name: "longitudinal_compliance_m_s_n",
                bound: bound(0.0, 0.2, 0.002),
            },
            Param {
                name: "turn_creep_s_rad",
                bound: bound(0.0, 50.0, 1.0),
            },
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        let f = &p.external_force;
        vec![
            f.force_x_n,
            f.force_y_n,
            f.lateral_compliance_m_s_n,
            f.longitudinal_compliance_m_s_n,
            f.turn_creep_s_rad,
        ]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        let f = &mut p.external_force;
        f.force_x_n = x[0];
        f.force_y_n = x[1];
        f.lateral_compliance_m_s_n = x[2];
        f.longitudinal_compliance_m_s_n = x[3];
        f.turn_creep_s_rad = x[4];
    }
    /// A small force toward +x, and creeps away from their zero bound: at exactly zero force
    /// the compliances have no gradient, and at zero compliance the turn growth has none.
    fn initial(&self, p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        let f = &p.external_force;
        vec![
            0.5,
            0.0,
            f.lateral_compliance_m_s_n,
            f.longitudinal_compliance_m_s_n.max(1e-3),
            f.turn_creep_s_rad.max(1.0),
        ]
    }
    /// Measured: the 5° MuJoCo slope's residual follows the heading (|ρ| 0.25–0.6) before the
    /// force is added; the same commands on flat ground passed the criterion with a spurious
    /// 0.6 N force when it was screened there too.
    fn evidence(&self) -> &'static [&'static str] {
        &["heading_sin", "heading_cos"]
    }
    fn describe(&self, p: &TwinParams) -> Option<String> {
        let f = &p.external_force;
        let size = f.force_x_n.hypot(f.force_y_n);
        // The creep at full force, straight and at 1 rad/s: what the velocities measured.
        let creep = |c: f64| (c * size, c * size * (1.0 + f.turn_creep_s_rad));
        let (long, long_turn) = creep(f.longitudinal_compliance_m_s_n);
        let (lat, lat_turn) = creep(f.lateral_compliance_m_s_n);
        Some(format!(
            "a constant force toward {} in the world frame: a side slope falling that way (or a \
             tow, or wind)? Driving straight the robot creeps {long:.3} m/s faster heading \
             along it and {lat:.3} m/s sideways heading across it, turning at 1 rad/s \
             {long_turn:.3} and {lat_turn:.3} m/s; {size:.2} N as the twin's force model \
             (m = {} kg) takes it",
            world_direction(f.force_x_n, f.force_y_n),
            f.mass_kg
        ))
    }
}

/// `+y (90°)`, `−x (180°)`, or `123° (0° = +x, 90° = +y)` for the world vector (x, y).
pub(crate) fn world_direction(x: f64, y: f64) -> String {
    let deg = y.atan2(x).to_degrees().rem_euclid(360.0);
    let axis = [
        (0.0, "+x"),
        (90.0, "+y"),
        (180.0, "-x"),
        (270.0, "-y"),
        (360.0, "+x"),
    ]
    .into_iter()
    .find(|(a, _)| (deg - a).abs() <= 10.0);
    match axis {
        Some((_, name)) => format!("world {name} ({deg:.0}°)"),
        None => format!("world {deg:.0}° (0° = +x, 90° = +y)"),
    }
}
