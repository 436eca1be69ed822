//! `world_force`: a constant force fixed in the world frame — a side slope, a tow, wind on the
//! canopy — → twin `external_force`.
use super::{bound, Candidate, Param};
use crate::sysid::data::Dataset;
use crate::sysid::simulate::Windows;
use crate::twin::{EffectName, TwinParams};

/// `v̇ += F·(cos θ, sin θ)/m`, `v_y += compliance·F·(−sin θ, cos θ)` (the twin's
/// [`ExternalForce`](crate::twin::effects::ExternalForce), its mass held). The fit finds the
/// force's world components, and so its direction, and how far the tyres let the body creep
/// sideways under it; evidence: residuals correlated with the heading's sine and cosine.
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
        ]
    }
    fn get(&self, p: &TwinParams) -> Vec<f64> {
        let f = &p.external_force;
        vec![f.force_x_n, f.force_y_n, f.lateral_compliance_m_s_n]
    }
    fn set(&self, p: &mut TwinParams, x: &[f64]) {
        p.external_force.force_x_n = x[0];
        p.external_force.force_y_n = x[1];
        p.external_force.lateral_compliance_m_s_n = x[2];
    }
    /// A small force toward +x: at exactly zero the compliance has no gradient.
    fn initial(&self, p: &TwinParams, _ds: &Dataset, _windows: &Windows) -> Vec<f64> {
        vec![0.5, 0.0, p.external_force.lateral_compliance_m_s_n]
    }
    fn describe(&self, p: &TwinParams) -> Option<String> {
        let f = &p.external_force;
        Some(format!(
            "a constant force of {:.2} N toward {} in the world frame: a side slope falling that \
             way (or a tow, or wind)? (as the twin's force model, m = {} kg, takes it)",
            f.force_x_n.hypot(f.force_y_n),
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
