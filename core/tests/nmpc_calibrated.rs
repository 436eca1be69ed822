//! Issue 18, item 1: the NMPC takes any model `phantom sysid` can return. For a sweep of
//! identified models — lag τ from 0 (ideal) through the 0.0115 s sysid measured on a MuJoCo
//! skid-steer to 0.5 s, yaw-rate gain 0.3–1.2, transport delay 0–0.3 s, and left/right
//! asymmetry with a yaw bias and speed slip — a twin with exactly those effects is driven
//! along one route by the NMPC calibrated from the same `TwinParams`
//! (`NmpcSettings::with_twin`) and by the uncalibrated one (its own default model).
//!
//! Asserted per model: the calibrated NMPC reaches the goal whenever the uncalibrated one does
//! (here: always), its RMS distance to the path is at most the uncalibrated one's plus
//! [`TOLERANCE_M`], every step's solver status is reported (a value per step, counted) and it
//! never fails a solve nor commands zero with the goal not reached. `--nocapture` prints the
//! table of figures.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod nmpc_common;
use phantom_core::expert::{BrakeReason, NmpcExpert, NmpcSettings, NmpcStatus, RobotState};
use phantom_core::sysid::candidates;
use phantom_core::twin::{EffectName, Twin, TwinInput, TwinParams};

/// How much worse (RMS distance to the path, m) the calibrated NMPC may track before the test
/// fails. Where the uncalibrated model is (nearly) right — τ ≈ 0.2 s, gain ≈ 1, no delay — the
/// two plans differ by a few millimetres either way: the default model's τ_v 0.25 s stands in
/// for a lag the twin does not have, and a plan that predicts a slower robot cuts corners
/// slightly differently. 5 mm is a tenth of the lateral accuracy the NMPC is tuned for (the
/// 0.05 m of the `tight_tolerance` configuration) and above that noise; every model where
/// calibration matters separates by far more.
const TOLERANCE_M: f64 = 0.005;

/// The route: a straight, a left turn, a right-angle and a reverse bend (both directions).
const ROUTE: [[f64; 2]; 5] = [[0.0, 0.0], [2.0, 0.0], [3.5, 1.5], [3.5, 3.0], [2.0, 3.5]];

/// Twin steps per NMPC period (0.02 s, the twin's default step).
const TWIN_STEPS: usize = 10;

/// Most simulated time per run, s (the route takes ≈ 12 s at 0.6 m/s).
const MAX_S: f64 = 40.0;

/// `effects` in the order `phantom sysid` writes a chain (the twin's stages from the wire to
/// the motor).
fn sysid_chain(effects: &[EffectName]) -> Vec<EffectName> {
    let mut chain = Vec::new();
    for e in effects {
        candidates::insert(&mut chain, *e);
    }
    chain
}

/// An identified model, as `phantom sysid` would write it.
#[derive(Clone, Copy)]
struct Case {
    tau_s: f64,
    gain: f64,
    delay_s: f64,
    /// Left/right asymmetry, rad/m; cases with it also have a yaw bias and speed slip.
    asym_rad_m: f64,
}

impl Case {
    fn twin(&self) -> TwinParams {
        use EffectName::*;
        let mut p = TwinParams {
            effects: sysid_chain(&[
                TransportDelay,
                OmegaGain,
                YawBias,
                LrAsymmetry,
                SpeedSlip,
                VelocityLimit,
                FirstOrderLag,
                AccelerationLimit,
            ]),
            ..TwinParams::default()
        };
        p.transport_delay.delay_s = self.delay_s;
        p.omega_gain.gain = self.gain;
        p.first_order_lag.tau_v_s = self.tau_s;
        p.first_order_lag.tau_omega_s = self.tau_s;
        p.lr_asymmetry.omega_per_v_rad_m = self.asym_rad_m;
        if self.asym_rad_m != 0.0 {
            p.yaw_bias.bias_rad_s = -0.08;
            p.speed_slip.k_s_m = 0.2;
        }
        p
    }
}

/// What one run measured.
struct Run {
    reached: bool,
    time_s: f64,
    rms_m: f64,
    max_m: f64,
    /// Steps whose status was a solved QP.
    solved: usize,
    /// Steps braking on a failed solve (each reported with its reason).
    failed: usize,
    /// Steps that commanded (0, 0) with the goal not reached while reporting a solve.
    silent_zeros: usize,
}

fn drive(settings: &NmpcSettings, twin_params: &TwinParams) -> Run {
    let mut nmpc = NmpcExpert::new(settings).unwrap();
    nmpc.set_waypoints(&ROUTE).unwrap();
    let mut twin = Twin::new(twin_params).unwrap();
    let dt = settings.dt_s;
    let (mut sq, mut n, mut max_m) = (0.0, 0usize, 0.0f64);
    let (mut solved, mut failed, mut silent_zeros) = (0, 0, 0);
    for k in 0..((MAX_S / dt) as u64) {
        let out = nmpc.step(&RobotState::from(twin.state()), k * (dt * 1e9) as u64);
        match out.status {
            NmpcStatus::Braking(BrakeReason::GoalReached) => {
                return Run {
                    reached: true,
                    time_s: k as f64 * dt,
                    rms_m: (sq / n as f64).sqrt(),
                    max_m,
                    solved,
                    failed,
                    silent_zeros,
                };
            }
            NmpcStatus::Braking(_) => failed += 1,
            NmpcStatus::Solved(_) => {
                solved += 1;
                if out.v_m_s == 0.0 && out.omega_rad_s == 0.0 {
                    silent_zeros += 1;
                }
            }
        }
        let cmd = TwinInput::new(out.v_m_s, out.omega_rad_s);
        for _ in 0..TWIN_STEPS {
            let s = twin.step(cmd, dt / TWIN_STEPS as f64);
            let d = nmpc_common::distance(&ROUTE, [s.x_m, s.y_m]);
            sq += d * d;
            max_m = max_m.max(d);
            n += 1;
        }
    }
    Run {
        reached: false,
        time_s: MAX_S,
        rms_m: (sq / n as f64).sqrt(),
        max_m,
        solved,
        failed,
        silent_zeros,
    }
}

/// The sweep: every τ with every gain would be 15 × 3 delays; this covering subset has every
/// τ with every gain (15 pairs), each pair with one delay so that every delay meets every gain
/// and every τ meets every delay at least once (a Latin-square cycle), plus the extremes
/// (τ 0 and 0.5 s with delay 0.3 s), the sysid model of issue 18 and two asymmetry cases.
fn cases() -> Vec<(String, Case)> {
    let taus = [0.0, 0.0115, 0.05, 0.2, 0.5];
    let gains = [0.3, 0.6, 1.2];
    let delays = [0.0, 0.1, 0.3];
    let mut out = Vec::new();
    for (i, &tau_s) in taus.iter().enumerate() {
        for (j, &gain) in gains.iter().enumerate() {
            let delay_s = delays[(i + j) % 3];
            let c = Case {
                tau_s,
                gain,
                delay_s,
                asym_rad_m: 0.0,
            };
            out.push((format!("grid {i}{j}"), c));
        }
    }
    let c = |tau_s, gain, delay_s, asym_rad_m| Case {
        tau_s,
        gain,
        delay_s,
        asym_rad_m,
    };
    out.push(("extreme".into(), c(0.0, 0.3, 0.3, 0.0)));
    out.push(("extreme".into(), c(0.5, 1.2, 0.3, 0.0)));
    out.push(("asymmetry".into(), c(0.05, 0.6, 0.1, 0.3)));
    out.push(("asymmetry".into(), c(0.2, 1.0, 0.0, -0.3)));
    out
}

#[test]
fn the_calibrated_nmpc_tracks_every_identified_model_at_least_as_well() {
    let own = NmpcSettings::default();
    let mut rows = Vec::new();
    // The model of issue 18: what sysid identified on a MuJoCo skid-steer on grass.
    use EffectName::*;
    let mut sysid = TwinParams {
        effects: sysid_chain(&[OmegaGain, VelocityLimit, FirstOrderLag, AccelerationLimit]),
        ..TwinParams::default()
    };
    sysid.omega_gain.gain = 0.447;
    sysid.first_order_lag.tau_v_s = 0.023;
    sysid.first_order_lag.tau_omega_s = 0.0115;
    let mut all: Vec<(String, String, TwinParams)> = cases()
        .into_iter()
        .map(|(name, c)| {
            let label = format!(
                "{:>6.4} {:>4.2} {:>4.2} {:>5.2}",
                c.tau_s, c.gain, c.delay_s, c.asym_rad_m
            );
            (name, label, c.twin())
        })
        .collect();
    // τ is τ_ω; its τ_v is 0.023 s.
    all.push(("sysid #18".into(), "0.0115 0.45 0.00  0.00".into(), sysid));
    println!(
        "{:<10} {:>6} {:>4} {:>4} {:>5} | {:^36} | {:^36}",
        "case", "tau_s", "gain", "del", "asym", "uncalibrated", "calibrated"
    );
    println!(
        "{:<33} | {:>5} {:>6} {:>7} {:>7} {:>4} | {:>5} {:>6} {:>7} {:>7} {:>4}",
        "", "goal", "t_s", "rms_m", "max_m", "fail", "goal", "t_s", "rms_m", "max_m", "fail"
    );
    for (name, label, twin) in &all {
        let cal = own.with_twin(twin);
        let (a, b) = (drive(&own, twin), drive(&cal, twin));
        let fmt = |r: &Run| {
            format!(
                "{:>5} {:>6.1} {:>7.4} {:>7.4} {:>4}",
                if r.reached { "yes" } else { "no" },
                r.time_s,
                r.rms_m,
                r.max_m,
                r.failed
            )
        };
        println!("{name:<10} {label} | {} | {}", fmt(&a), fmt(&b));
        rows.push((name.clone(), label.clone(), a, b));
    }
    for (name, label, a, b) in &rows {
        let case = format!("{name} ({label})");
        // Every step reported a status: solved or braking with a reason.
        assert!(b.solved + b.failed > 0 && a.solved + a.failed > 0, "{case}");
        assert_eq!(b.failed, 0, "{case}: the calibrated NMPC failed solves");
        assert_eq!(b.silent_zeros, 0, "{case}: commanded zero while solved");
        assert_eq!(
            a.silent_zeros, 0,
            "{case}: uncalibrated commanded zero while solved"
        );
        assert!(
            b.reached,
            "{case}: the calibrated NMPC did not reach the goal"
        );
        assert!(
            b.rms_m <= a.rms_m + TOLERANCE_M,
            "{case}: calibrated RMS {:.4} m vs uncalibrated {:.4} m",
            b.rms_m,
            a.rms_m
        );
    }
}

/// A twin as sysid writes it with a yaw gain of 0.6, a lag (τ_v, τ_ω), the twin's limits and
/// `extra` effects.
fn limited_twin(extra: &[EffectName], tau_v_s: f64, tau_omega_s: f64) -> TwinParams {
    use EffectName::*;
    let mut effects = vec![OmegaGain, VelocityLimit, FirstOrderLag, AccelerationLimit];
    effects.extend(extra);
    let mut p = TwinParams {
        effects: sysid_chain(&effects),
        ..TwinParams::default()
    };
    p.omega_gain.gain = 0.6;
    p.first_order_lag.tau_v_s = tau_v_s;
    p.first_order_lag.tau_omega_s = tau_omega_s;
    p
}

/// Issue 27, item 4: what sysid adds beyond the library reaches the NMPC. A twin as sysid
/// writes it for a robot on a side slope — a yaw gain and lag, a world force of 15 N falling
/// toward +y (`world_force`) and a heading-dependent yaw pull discovery found
/// (`residual_terms`: ω += 0.3 sin θ, v += 0.05 cos θ) — is driven along the route by the NMPC
/// calibrated from all of it and by the NMPC calibrated from the same twin without the two new
/// effects (what the prediction took before). With them it tracks closer (RMS distance to the
/// path, by more than 3 mm), reaches the goal and never fails a solve.
#[test]
fn the_world_force_and_discovered_terms_make_the_calibrated_nmpc_track_better() {
    use phantom_core::twin::effects::{Term, TermChannel, TermFeature};
    use EffectName::*;
    let mut slope = limited_twin(&[ExternalForce, ResidualTerms], 0.2, 0.1);
    slope.external_force.force_y_n = 15.0;
    let term = |channel, feature, coefficient| Term {
        channel,
        feature,
        coefficient,
        ci95: None,
    };
    slope.residual_terms.terms = vec![
        term(TermChannel::W, TermFeature::SinHeading, 0.3),
        term(TermChannel::V, TermFeature::CosHeading, 0.05),
    ];
    assert_eq!(slope.validate(), Ok(()));
    let mut library_only = slope.clone();
    library_only
        .effects
        .retain(|e| *e != ExternalForce && *e != ResidualTerms);
    // The QP's wall-clock limit off: on a loaded machine a timed-out solve would brake, and
    // the comparison is of the two models, not of the machine.
    let own = NmpcSettings {
        qp_time_limit_s: 10.0,
        ..NmpcSettings::default()
    };
    let (with, without) = (own.with_twin(&slope), own.with_twin(&library_only));
    assert_eq!(with.model.force_y_n, 15.0);
    assert_eq!(with.model.terms.len(), 2);
    drive_with_and_without("slope twin", &with, &without, &slope);
}

/// Drives `twin` with the NMPC predicting with the new effects (`with`) and without them;
/// prints both and asserts the one with them reaches the goal without a failed solve and
/// tracks closer by more than 3 mm (well above the few millimetres two equally good plans
/// differ by, [`TOLERANCE_M`]). Returns (without, with).
fn drive_with_and_without(
    label: &str,
    with: &NmpcSettings,
    without: &NmpcSettings,
    twin: &TwinParams,
) -> (Run, Run) {
    let (a, b) = (drive(without, twin), drive(with, twin));
    println!(
        "{label}: without the new effects rms {:.4} m max {:.4} m t {:.1} s reached {}; \
         with them rms {:.4} m max {:.4} m t {:.1} s reached {}",
        a.rms_m, a.max_m, a.time_s, a.reached, b.rms_m, b.max_m, b.time_s, b.reached
    );
    assert!(b.reached && b.failed == 0 && b.silent_zeros == 0);
    assert!(
        b.rms_m < a.rms_m - 0.003,
        "with {:.4} m vs without {:.4} m",
        b.rms_m,
        a.rms_m
    );
    (a, b)
}

/// Issue 27, item 4, for what moves the robot sideways or slower than its wheels: a twin as
/// sysid writes it for a skid-steer whose odometry frame sits ahead of its turning centre
/// (discovery's lever arm, `residual_terms` v_y += 0.15 ω), that slides outward in turns
/// (`lateral_slip`) and whose body moves at 80 % of its wheels' speed and 85 % of their yaw
/// rate (`wheel_slip`), driven by the NMPC calibrated from all of it and by the NMPC
/// calibrated from the same twin without those three (what the prediction took before they
/// reached it). With them it tracks closer and reaches the goal sooner or as soon.
#[test]
fn lateral_motion_and_wheel_slip_make_the_calibrated_nmpc_track_better() {
    use phantom_core::twin::effects::{Term, TermChannel, TermFeature};
    use EffectName::*;
    let mut skid = limited_twin(&[ResidualTerms, LateralSlip, WheelSlip], 0.15, 0.08);
    skid.residual_terms.terms = vec![Term {
        channel: TermChannel::Vy,
        feature: TermFeature::W,
        coefficient: 0.15,
        ci95: None,
    }];
    skid.lateral_slip.k_s = -0.08;
    skid.wheel_slip.v_efficiency = 0.8;
    skid.wheel_slip.omega_efficiency = 0.85;
    assert_eq!(skid.validate(), Ok(()));
    let mut library_only = skid.clone();
    library_only
        .effects
        .retain(|e| ![ResidualTerms, LateralSlip, WheelSlip].contains(e));
    let own = NmpcSettings {
        qp_time_limit_s: 10.0,
        ..NmpcSettings::default()
    };
    let (with, without) = (own.with_twin(&skid), own.with_twin(&library_only));
    assert_eq!(
        (with.model.v_efficiency, with.model.lateral_slip_s),
        (0.8, -0.08)
    );
    let (a, b) = drive_with_and_without("skid twin", &with, &without, &skid);
    assert!(b.time_s <= a.time_s + 0.2, "{} vs {} s", b.time_s, a.time_s);
}
