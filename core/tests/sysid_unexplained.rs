//! An effect outside the library — a yaw-rate pull ∝ sin θ (a cross slope: the pull depends on
//! the heading) — must be reported as unexplained structure, not silently absorbed.
use phantom_core::sysid::{identify, OdomSample, Recording, SysidSettings};
use phantom_core::twin::{EffectName, TwinParams};

mod sysid_common;

#[test]
fn heading_dependent_pull_is_reported_as_unexplained() {
    // Record with a known gain, then add the pull to the yaw rate and re-integrate the pose, so
    // the data holds an effect no candidate can express.
    let truth = TwinParams {
        effects: vec![EffectName::OmegaGain],
        ..TwinParams::default()
    };
    let rec = sysid_common::record(&truth, 60.0, 11);
    let amp = 0.25;
    let mut odom: Vec<OdomSample> = Vec::with_capacity(rec.odom.len());
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let mut last_t = rec.odom[0].t_ns;
    for o in &rec.odom {
        let dt = (o.t_ns.saturating_sub(last_t)) as f64 * 1e-9;
        last_t = o.t_ns;
        let w = o.omega_rad_s + amp * th.sin();
        th += w * dt;
        x += o.v_m_s * th.cos() * dt;
        y += o.v_m_s * th.sin() * dt;
        odom.push(OdomSample {
            x_m: x,
            y_m: y,
            theta_rad: th,
            omega_rad_s: w,
            ..*o
        });
    }
    let rec = Recording { odom, ..rec };
    let start = TwinParams {
        effects: vec![EffectName::OmegaGain],
        ..TwinParams::default()
    };
    // What is found is the point here; the intervals have their own tests.
    let no_intervals = SysidSettings {
        bootstrap_resamples: 0,
        ..SysidSettings::default()
    };
    let out = identify(&[rec], &start, &no_intervals).expect("identifies");
    let r = &out.report;
    let json = serde_json::to_string_pretty(r).expect("serialises");
    eprintln!("{json}");
    assert!(!r.residual_white, "{json}");
    let w_items: Vec<_> = r.unexplained.iter().filter(|u| u.channel == "w").collect();
    assert!(
        w_items
            .iter()
            .any(|u| u.kind == "autocorrelation" && u.lags.contains(&1)),
        "{json}"
    );
    assert!(
        w_items
            .iter()
            .any(|u| u.signal == Some("heading_sin") && u.rho > 0.5),
        "{json}"
    );
}
