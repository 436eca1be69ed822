//! One robot on three terrains that differ in their main effect, the yaw gain (0.14, 0.07 and
//! 0.49, as the MuJoCo skid-steer on grass, asphalt and granular ground), each with its own
//! lags and one terrain's own slip. Identified one by one and spanned, the twin must carry a
//! yaw gain whose range holds every terrain's own value — the one `identify` finds on that
//! recording alone — and every effect some terrain selected, with no deadband standing in for
//! the spread of gains.
use phantom_core::sysid::{identify, identify_per_recording, Outcome, SysidError, SysidSettings};
use phantom_core::twin::{EffectName, TwinParams};

mod sysid_common;
use sysid_common::record;

/// A terrain: its yaw gain and lags, and one more effect where it has one.
fn terrain(gain: f64, tau_v_s: f64, extra: Option<EffectName>) -> TwinParams {
    let mut p = TwinParams {
        effects: vec![EffectName::OmegaGain, EffectName::FirstOrderLag],
        ..TwinParams::default()
    };
    p.omega_gain.gain = gain;
    p.first_order_lag.tau_v_s = tau_v_s;
    p.first_order_lag.tau_omega_s = 0.08;
    match extra {
        Some(EffectName::SpeedSlip) => p.speed_slip.k_s_m = 0.3,
        Some(EffectName::LateralSlip) => p.lateral_slip.k_s = 0.08,
        _ => {}
    }
    p.effects.extend(extra);
    p
}

fn gain_of(o: &Outcome) -> Option<f64> {
    o.params
        .effects
        .contains(&EffectName::OmegaGain)
        .then_some(o.params.omega_gain.gain)
}

#[test]
fn each_terrain_keeps_its_yaw_gain_in_the_spanning_twin() {
    let truths = [
        terrain(0.14, 0.07, None),
        terrain(0.07, 0.05, Some(EffectName::SpeedSlip)),
        terrain(0.49, 0.11, Some(EffectName::LateralSlip)),
    ];
    let recs: Vec<_> = (truths.iter().enumerate())
        .map(|(i, t)| record(t, 60.0, 11 + i as u64))
        .collect();
    let start = TwinParams {
        effects: vec![],
        ..TwinParams::default()
    };
    let s = SysidSettings {
        bootstrap_resamples: 20,
        ..SysidSettings::default()
    };
    let values_only = SysidSettings {
        bootstrap_resamples: 0,
        ..s.clone()
    };
    let alone: Vec<Outcome> = (recs.iter())
        .map(|r| identify(std::slice::from_ref(r), &start, &values_only).expect("identifies"))
        .collect();
    let each = identify_per_recording(&recs, &start, &s).expect("identifies one by one");
    let twin = &each.outcome.params;
    let report = &each.outcome.report;
    eprintln!(
        "spanning twin: {:?} {:?}; dropped {:?}",
        twin.effects, twin.uncertainty, report.dropped
    );
    assert_eq!(twin.validate(), Ok(()));
    let [lo, hi] = twin
        .uncertainty
        .get(EffectName::OmegaGain, "gain")
        .expect("a yaw gain range");
    let near = |x: f64, truth: f64| (x - truth).abs() <= 0.1 * truth;
    for ((a, t), f) in alone.iter().zip(&truths).zip(&each.recordings) {
        let truth = t.omega_gain.gain;
        let refit = f.params.omega_gain.gain;
        eprintln!(
            "truth {truth}: alone {:?} (gain {:?}), pose error {:.4}; with the union: gain \
             {refit:.4}, pose error {:.4}",
            f.selected,
            gain_of(a),
            a.report.error_after.pose_err,
            f.error_after.pose_err
        );
        // Inside the per-recording identification each selects what it selects alone.
        let names: Vec<&str> = a.report.effects.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(f.selected, names);
        // Every terrain's gain is in the range: as identified alone where its own search keeps
        // a gain (one may imitate a small gain with a yaw saturation instead), and as refitted
        // with the union on every one.
        if let Some(own) = gain_of(a) {
            assert!(near(own, truth), "alone {own}, truth {truth}");
            assert!(lo <= own && own <= hi, "{own} outside [{lo}, {hi}]");
        }
        assert!(near(refit, truth), "with the union {refit}, truth {truth}");
        assert!(lo <= refit && refit <= hi, "{refit} outside [{lo}, {hi}]");
        // The union predicts each terrain about as well as its own selection does.
        let (own_err, union_err) = (a.report.error_after.pose_err, f.error_after.pose_err);
        assert!(
            union_err <= 1.2 * own_err + 0.002,
            "{own_err} -> {union_err}"
        );
    }
    assert!(
        !twin.effects.contains(&EffectName::Deadband) || twin.deadband.omega_rad_s < 0.05,
        "a yaw deadband of {} rad/s in {:?}",
        twin.deadband.omega_rad_s,
        twin.effects
    );
    // One terrain's slip, absent on the others: the range runs from about none to it.
    for (effect, field, truth) in [
        (EffectName::SpeedSlip, "k_s_m", 0.3),
        (EffectName::LateralSlip, "k_s", 0.08),
    ] {
        let [a, b] = twin.uncertainty.get(effect, field).expect("a range");
        assert!(
            a <= 0.1 * truth && b >= 0.9 * truth,
            "{effect:?}.{field} [{a}, {b}]"
        );
    }
    let selected_by = |name: &str| {
        (report.effects.iter())
            .find(|e| e.name == name)
            .map(|e| e.selected_by.clone())
    };
    assert_eq!(selected_by("lateral_slip"), Some(vec![2]));
    let gain_by = selected_by("yaw_gain").expect("selected");
    assert!(gain_by.contains(&0) && gain_by.contains(&2), "{gain_by:?}");
}

/// A recording too short to be identified alone (no validation block) is named, with why.
#[test]
fn a_recording_too_short_alone_is_named() {
    let t = terrain(0.3, 0.1, None);
    let recs = [record(&t, 15.0, 1), record(&t, 60.0, 2)];
    let start = TwinParams {
        effects: vec![],
        ..TwinParams::default()
    };
    let e = identify_per_recording(&recs, &start, &SysidSettings::default())
        .expect_err("15 s has no validation block");
    assert!(
        matches!(&e, SysidError::Recording { recording: 0, error } if **error == SysidError::NoWindows("validation")),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("recording 0 alone: no usable validation windows"),
        "{e}"
    );
}
