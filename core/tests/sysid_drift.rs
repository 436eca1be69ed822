//! Drift (issue 27, item 3): a yaw gain that falls from 0.7 to 0.5 halfway through a 120 s
//! recording is fitted as one average by the pooled fit; the windowed fits find it drifting
//! downward, each span's twin carrying its own gain (the first 0.7, the last below 0.6). The same recording with a constant gain
//! shows no drift.
use phantom_core::sysid::{identify, OdomSample, Recording, SysidSettings};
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
    let a = sysid_common::record(&gain(early), 120.0, 5);
    let b = sysid_common::record(&gain(late), 120.0, 5);
    assert_eq!(a.cmd, b.cmd);
    let t0 = a.odom[0].t_ns;
    let half = |o: &OdomSample| o.t_ns - t0 < 60_000_000_000;
    let odom = (a.odom.iter().filter(|o| half(o)))
        .chain(b.odom.iter().filter(|o| !half(o)))
        .copied()
        .collect();
    Recording { odom, ..a }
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
