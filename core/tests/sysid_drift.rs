//! Drift (issue 27, item 3): a yaw gain that falls from 0.7 to 0.5 halfway through a 120 s
//! recording is fitted as one average by the pooled fit; the windowed fits find it drifting
//! downward, each span's twin carrying its own gain (the first 0.7, the last below 0.6). The
//! same recording with a constant gain shows no drift. A gain sagging steadily over the
//! recording is what discovery's clock terms take: a yaw-rate term ∝ command × time is added,
//! and the twin predicts the sagging recording about as well as the steady one.
use phantom_core::sysid::{identify, OdomSample, Recording, SysidSettings};
use phantom_core::twin::effects::TermChannel;
use phantom_core::twin::{EffectName, TwinParams};

mod sysid_common;

fn gain(g: f64) -> TwinParams {
    let mut p = TwinParams {
        effects: vec![EffectName::OmegaGain, EffectName::FirstOrderLag],
        ..TwinParams::default()
    };
    p.omega_gain.gain = g;
    p
}

/// 120 s of the same commands (one seed); odometry from a gain of `early` before 60 s and of
/// `late` after (the command stream does not depend on the twin, so both records share it).
fn recording(early: f64, late: f64) -> Recording {
    staircase(&[early, late])
}

/// 120 s of the same commands, the odometry from `gains[i]` over the i-th of equal spans.
/// Each span's odometry is the twin run from the recording's start with that gain, so a step
/// moves the pose: the odometry's pose jumps, its velocities do not.
fn staircase(gains: &[f64]) -> Recording {
    let recs: Vec<Recording> = gains
        .iter()
        .map(|g| sysid_common::record(&gain(*g), 120.0, 5))
        .collect();
    assert!(recs.iter().all(|r| r.cmd == recs[0].cmd));
    let t0 = recs[0].odom[0].t_ns;
    let span_ns = 120_000_000_000 / gains.len() as u64;
    let span_of = |o: &OdomSample| (((o.t_ns - t0) / span_ns) as usize).min(gains.len() - 1);
    let odom = (0..recs[0].odom.len())
        .map(|k| {
            let i = span_of(&recs[0].odom[k]);
            recs[i].odom[k]
        })
        .collect();
    Recording {
        odom,
        ..recs[0].clone()
    }
}

fn run(rec: Recording) -> phantom_core::sysid::Outcome {
    let s = SysidSettings {
        bootstrap_resamples: 20,
        ..SysidSettings::default()
    };
    identify(&[rec], &gain(1.0), &s).expect("identifies")
}

#[test]
fn a_gain_that_falls_halfway_is_reported_as_drift_and_a_constant_one_is_not() {
    let out = run(recording(0.7, 0.5));
    let w = out.report.windowed.as_ref().expect("windowed fits");
    for sp in &w.spans {
        eprintln!(
            "{:?} s, {} windows: gain {:.4}, held-out pose error whole/own {:?}",
            sp.t_s, sp.windows, sp.twin.omega_gain.gain, sp.pose_err_whole_own
        );
    }
    assert!(w.spans.len() >= 2, "{:?}", w.spans.len());
    let d = w
        .drift
        .iter()
        .find(|d| d.name == "yaw_gain.gain")
        .unwrap_or_else(|| panic!("no yaw gain drift in {:?}", w.drift));
    eprintln!("{}", d.text);
    assert!(d.trend_per_min < 0.0 && d.change < -0.1, "{d:?}");
    let (first, last) = (&w.spans[0].twin, &w.spans[w.spans.len() - 1].twin);
    // The first span (0-40 s) is all 0.7; the last one fitted (40-80 s with 5 fit windows
    // needed, the 80-120 s span has 4) holds most of the change.
    assert!(
        (first.omega_gain.gain - 0.7).abs() < 0.03,
        "{}",
        first.omega_gain.gain
    );
    assert!(last.omega_gain.gain < 0.6, "{}", last.omega_gain.gain);
    // Each span's twin judged on its span's held-out starts, beside the average twin. A step
    // change inside a span (here at 60 s, in the 40-80 s span) is not what a span's twin
    // captures: there the average predicts as well or better, and the report shows it.
    let pw = w.piecewise.expect("held-out starts in the spans");
    eprintln!("{pw:?}");
    let per_span: usize = w.spans.iter().map(|sp| sp.validation_starts).sum();
    assert!(pw.starts >= 10 && pw.starts == per_span, "{pw:?}");
    assert!(pw.span_pose_err > 0.0 && pw.whole_pose_err > 0.0, "{pw:?}");

    let steady = run(recording(0.6, 0.6));
    let w = steady.report.windowed.as_ref().expect("windowed fits");
    assert!(w.drift.is_empty(), "{:?}", w.drift);
}

#[test]
fn a_gain_sagging_over_the_recording_is_added_as_a_clock_term() {
    // 0.7 falling to 0.5 in twelve 10 s steps.
    let gains: Vec<f64> = (0..12).map(|i| 0.7 - 0.2 * i as f64 / 11.0).collect();
    let sag = run(staircase(&gains));
    let steady = run(recording(0.6, 0.6));
    let terms = &sag.params.residual_terms;
    eprintln!("{:?}", sag.report.discovery);
    let clock = terms
        .terms
        .iter()
        .find(|t| t.feature.reads_clock() && t.channel == TermChannel::W)
        .unwrap_or_else(|| panic!("no yaw-rate clock term in {terms:?}"));
    // The yaw rate falls with time (the sign of the term against the command's).
    assert!(clock.coefficient < 0.0, "{clock:?}");
    assert!((terms.time_span_s - 120.0).abs() < 1.0, "{terms:?}");
    let says = sag
        .report
        .effects
        .iter()
        .find(|e| e.name == "residual_terms")
        .and_then(|e| e.says.clone())
        .unwrap_or_default();
    assert!(says.contains("yaw rate falling"), "{says}");
    let (e_sag, e_steady) = (
        sag.report.error_after.pose_err,
        steady.report.error_after.pose_err,
    );
    eprintln!("pose error at 2 s: sagging {e_sag:.4} m, steady {e_steady:.4} m");
    assert!(e_sag <= 1.5 * e_steady, "{e_sag} against {e_steady}");
    // Nothing reads the clock on the steady recording.
    assert!(
        !steady
            .params
            .residual_terms
            .terms
            .iter()
            .any(|t| t.feature.reads_clock()),
        "{:?}",
        steady.params.residual_terms
    );
}
