//! An effect outside the library — a yaw-rate pull ∝ sin θ (a cross slope: the pull depends on
//! the heading) — is reported as unexplained structure by the library search, not silently
//! absorbed into a library effect; discovery then fits it as the term it is.
use phantom_core::sysid::{identify, OdomSample, Recording, SysidSettings};
use phantom_core::twin::{EffectName, TwinParams};

mod sysid_common;

/// Twin data with the pull `ω += 0.25 sin θ` added to the yaw rate.
fn pulled() -> phantom_core::sysid::Recording {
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
    Recording { odom, ..rec }
}

#[test]
fn heading_dependent_pull_is_reported_as_unexplained() {
    let rec = pulled();
    let start = TwinParams {
        effects: vec![EffectName::OmegaGain],
        ..TwinParams::default()
    };
    // What is found is the point here; the intervals have their own tests.
    let no_intervals = SysidSettings {
        bootstrap_resamples: 0,
        discover: false,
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

/// With discovery, the same pull is added as `residual_terms` with the term `w.sin_heading`
/// within 10 % of 0.25 rad/s, nothing else is needed to cut the pose error below half, the
/// report says it depends on the heading, and the twin file round-trips with it.
#[test]
fn discovery_adds_the_heading_dependent_pull() {
    let start = TwinParams {
        effects: vec![EffectName::OmegaGain],
        ..TwinParams::default()
    };
    let s = SysidSettings {
        bootstrap_resamples: 10,
        ..SysidSettings::default()
    };
    let out = identify(&[pulled()], &start, &s).expect("identifies");
    let r = &out.report;
    let json = serde_json::to_string_pretty(r).expect("serialises");
    eprintln!("{json}");
    let d = r.discovery.as_ref().expect("discovery ran");
    assert!(d.kept, "{json}");
    let e = r
        .effects
        .iter()
        .find(|e| e.name == "residual_terms")
        .expect("residual_terms added");
    let c = e.params["w.sin_heading"];
    assert!((c - 0.25).abs() <= 0.025, "w.sin_heading {c}");
    assert!(
        e.says.as_deref().is_some_and(|t| t.contains("heading")),
        "{json}"
    );
    let t = out
        .params
        .residual_terms
        .terms
        .iter()
        .find(|t| t.name() == "w.sin_heading")
        .expect("term in the twin");
    let [lo, hi] = t.ci95.expect("interval");
    assert!(lo <= c && c <= hi, "{lo} {c} {hi}");
    let without = identify(
        &[pulled()],
        &start,
        &SysidSettings {
            bootstrap_resamples: 0,
            discover: false,
            ..SysidSettings::default()
        },
    )
    .expect("identifies");
    assert!(
        r.error_after.pose_err < 0.5 * without.report.error_after.pose_err,
        "{} vs {} without discovery",
        r.error_after.pose_err,
        without.report.error_after.pose_err
    );
    let yaml = serde_norway::to_string(&out.params).expect("serialises");
    let back: TwinParams = serde_norway::from_str(&yaml).expect("parses");
    assert_eq!(back.validate(), Ok(()));
    assert_eq!(back.residual_terms, out.params.residual_terms);
}
