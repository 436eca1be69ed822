//! Sysid on twin data with one library effect injected: the tool must name it, recover its
//! parameters within 10 % and cut the validation error by ≥ 3×. The data has field problems:
//! odometry noise, dropped messages (and one 0.6 s outage), timestamp jitter, a 6 s stop.
use phantom_core::sysid::{identify, CmdSample, OdomSample, Recording, SysidSettings};
use phantom_core::twin::{BodyVelocity, EffectName, Twin, TwinEffect, TwinInput, TwinParams};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

const MS: u64 = 1_000_000;
/// Bag epoch offset (nonzero, as in a real bag).
const T0: u64 = 1_700_000_000_000_000_000;

/// A rich random command sequence (piecewise constant, 0.3–1.5 s holds, stops) driven through
/// a twin with `truth`, recorded as a field robot would.
pub fn record(truth: &TwinParams, duration_s: f64, seed: u64) -> Recording {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).expect("valid");
    let dt = 0.02;
    // Commands on a 0.1 s publishing grid.
    let n_pub = (duration_s / 0.1) as usize;
    let mut cmds = Vec::with_capacity(n_pub);
    let mut hold = 0usize;
    let mut u = TwinInput::default();
    for i in 0..n_pub {
        let t = i as f64 * 0.1;
        if hold == 0 {
            hold = rng.random_range(3..16);
            u = if rng.random::<f64>() < 0.15 {
                TwinInput::default()
            } else {
                TwinInput::new(rng.random_range(-0.4..1.0), rng.random_range(-1.8..1.8))
            };
        }
        hold -= 1;
        let stop = (20.0..26.0).contains(&t);
        let c = if stop { TwinInput::default() } else { u };
        if rng.random::<f64>() < 0.03 {
            continue; // dropped
        }
        cmds.push(CmdSample {
            t_ns: T0 + i as u64 * 100 * MS + rng.random_range(0..2 * MS),
            v_m_s: c.v_m_s,
            omega_rad_s: c.omega_rad_s,
        });
    }
    let mut twin = Twin::new(truth).expect("valid truth");
    let mut odom = vec![];
    let steps = (duration_s / dt) as usize;
    let mut ci = 0;
    for k in 0..steps {
        let t_ns = T0 + k as u64 * 20 * MS;
        while ci + 1 < cmds.len() && cmds[ci + 1].t_ns <= t_ns {
            ci += 1;
        }
        let c = if cmds[ci].t_ns <= t_ns {
            TwinInput::new(cmds[ci].v_m_s, cmds[ci].omega_rad_s)
        } else {
            TwinInput::default()
        };
        let s = twin.step(c, dt);
        let mut b = BodyVelocity {
            vx_m_s: s.v_m_s,
            vy_m_s: 0.0,
            omega_rad_s: s.omega_rad_s,
        };
        for e in twin.effects() {
            b = e.body(b, &s);
        }
        let t_meas = t_ns + 20 * MS;
        let outage = (40_000..40_600).contains(&((t_meas - T0) / MS));
        if outage || rng.random::<f64>() < 0.03 {
            continue;
        }
        let mut nz = |sd: f64| sd * n01.sample(&mut rng);
        odom.push(OdomSample {
            t_ns: (t_meas as i64 + (nz(1.0) * MS as f64) as i64) as u64,
            x_m: s.x_m + nz(0.003),
            y_m: s.y_m + nz(0.003),
            theta_rad: (s.theta_rad + nz(0.003)).sin().atan2((s.theta_rad).cos()),
            v_m_s: b.vx_m_s + nz(0.01),
            vy_m_s: b.vy_m_s + nz(0.01),
            omega_rad_s: b.omega_rad_s + nz(0.02),
        });
    }
    Recording {
        cmd: cmds,
        odom,
        gyro: vec![],
    }
}

fn truth(effect: EffectName, set: impl Fn(&mut TwinParams)) -> TwinParams {
    let mut p = TwinParams {
        effects: vec![effect],
        ..TwinParams::default()
    };
    set(&mut p);
    p
}

fn check(name: &str, effect: EffectName, set: impl Fn(&mut TwinParams), expect: &[(&str, f64)]) {
    let truth = truth(effect, set);
    let rec = record(&truth, 60.0, 7);
    let start = TwinParams {
        effects: vec![],
        ..TwinParams::default()
    };
    let out = identify(&[rec], &start, &SysidSettings::default()).expect("identifies");
    let r = &out.report;
    let json = serde_json::to_string_pretty(r).expect("serialises");
    eprintln!("{name}: {json}");
    assert_eq!(
        r.effects.first().map(|e| e.name.as_str()),
        Some(name),
        "{json}"
    );
    let found = &r.effects[0];
    for (p, v) in expect {
        let got = found.params[*p];
        assert!(
            (got - v).abs() <= 0.1 * v.abs(),
            "{name}.{p} = {got}, truth {v}"
        );
    }
    let (b, a) = (r.error_before, r.error_after);
    assert!(
        b.pose_err >= 3.0 * a.pose_err,
        "pose {} -> {}",
        b.pose_err,
        a.pose_err
    );
    if name != "lateral_slip" {
        assert!(
            b.v_rmse >= 3.0 * a.v_rmse || b.w_rmse >= 3.0 * a.w_rmse,
            "v {} -> {}, w {} -> {}",
            b.v_rmse,
            a.v_rmse,
            b.w_rmse,
            a.w_rmse
        );
    }
}

#[test]
fn finds_delay() {
    check(
        "delay",
        EffectName::TransportDelay,
        |p| p.transport_delay.delay_s = 0.15,
        &[("delay_s", 0.15)],
    );
}

#[test]
fn finds_first_order_lag() {
    check(
        "first_order_lag",
        EffectName::FirstOrderLag,
        |p| {
            p.first_order_lag.tau_v_s = 0.3;
            p.first_order_lag.tau_omega_s = 0.2;
        },
        &[("tau_v_s", 0.3), ("tau_omega_s", 0.2)],
    );
}

#[test]
fn finds_yaw_gain() {
    check(
        "yaw_gain",
        EffectName::OmegaGain,
        |p| p.omega_gain.gain = 0.65,
        &[("gain", 0.65)],
    );
}

#[test]
fn finds_yaw_bias() {
    check(
        "yaw_bias",
        EffectName::YawBias,
        |p| p.yaw_bias.bias_rad_s = 0.12,
        &[("bias_rad_s", 0.12)],
    );
}

#[test]
fn finds_lr_asymmetry() {
    check(
        "lr_asymmetry",
        EffectName::LrAsymmetry,
        |p| p.lr_asymmetry.omega_per_v_rad_m = 0.2,
        &[("omega_per_v_rad_m", 0.2)],
    );
}

#[test]
fn finds_speed_slip() {
    check(
        "speed_slip",
        EffectName::SpeedSlip,
        |p| p.speed_slip.k_s_m = 0.3,
        &[("k_s_m", 0.3)],
    );
}

#[test]
fn finds_lateral_slip() {
    check(
        "lateral_slip",
        EffectName::LateralSlip,
        |p| p.lateral_slip.k_s = 0.08,
        &[("k_s", 0.08)],
    );
}

#[test]
fn finds_saturation() {
    check(
        "saturation",
        EffectName::VelocityLimit,
        |p| {
            p.velocity_limit.v_max_m_s = 0.6;
            p.velocity_limit.v_min_m_s = -0.6;
            p.velocity_limit.omega_max_rad_s = 1.0;
        },
        &[("v_max_m_s", 0.6), ("omega_max_rad_s", 1.0)],
    );
}

#[test]
fn finds_rate_limit() {
    check(
        "rate_limit",
        EffectName::AccelerationLimit,
        |p| {
            p.acceleration_limit.a_max_m_s2 = 0.8;
            p.acceleration_limit.alpha_max_rad_s2 = 3.0;
        },
        &[("a_max_m_s2", 0.8), ("alpha_max_rad_s2", 3.0)],
    );
}

#[test]
fn finds_deadband() {
    check(
        "deadband",
        EffectName::Deadband,
        |p| {
            p.deadband.v_m_s = 0.12;
            p.deadband.omega_rad_s = 0.25;
        },
        &[("v_m_s", 0.12), ("omega_rad_s", 0.25)],
    );
}
