//! Sysid on twin data with one library effect injected: the tool must name it, recover its
//! parameters within 10 % and cut the validation error by ≥ 3×. The data has field problems:
//! odometry noise, dropped messages (and one 0.6 s outage), timestamp jitter, a 6 s stop.
use phantom_core::sysid::{identify, SysidSettings};
use phantom_core::twin::{EffectName, TwinParams};

mod sysid_common;
use sysid_common::record;

fn truth(effect: EffectName, set: impl Fn(&mut TwinParams)) -> TwinParams {
    let mut p = TwinParams {
        effects: vec![effect],
        ..TwinParams::default()
    };
    set(&mut p);
    p
}

/// Returns the found effect's parameters.
fn check(
    name: &str,
    effect: EffectName,
    set: impl Fn(&mut TwinParams),
    expect: &[(&str, f64)],
) -> std::collections::BTreeMap<String, f64> {
    let truth = truth(effect, set);
    let rec = record(&truth, 60.0, 7);
    let start = TwinParams {
        effects: vec![],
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
    // Lateral slip and a world force (on an ideal actuator, its lateral creep) move the pose,
    // not v or ω.
    if name != "lateral_slip" && name != "world_force" {
        assert!(
            b.v_rmse >= 3.0 * a.v_rmse || b.w_rmse >= 3.0 * a.w_rmse,
            "v {} -> {}, w {} -> {}",
            b.v_rmse,
            a.v_rmse,
            b.w_rmse,
            a.w_rmse
        );
    }
    r.effects[0].params.clone()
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

/// A side slope: a constant force fixed in the world (here 20 N along world +y with the
/// twin's default compliance), found with its direction and the lateral creep it causes,
/// `c_lat·F` = 0.1 m/s. The force's size alone is weakly identified (the creep fixes `c·F`;
/// only the acceleration `F/m`, small on an ideal actuator, separates them): measured 22.4 N.
#[test]
fn finds_world_force() {
    let p = check(
        "world_force",
        EffectName::ExternalForce,
        |p| p.external_force.force_y_n = 20.0,
        &[],
    );
    let (fx, fy) = (p["force_x_n"], p["force_y_n"]);
    let creep = p["lateral_compliance_m_s_n"] * fx.hypot(fy);
    assert!((creep - 0.1).abs() <= 0.01, "creep {creep} m/s, truth 0.1");
    assert!(fx.atan2(fy).abs() <= 0.1, "force ({fx}, {fy}) not along +y");
    assert!((fy - 20.0).abs() <= 0.25 * 20.0, "force_y_n {fy}, truth 20");
}

#[test]
fn finds_wheel_slip() {
    check(
        "wheel_slip",
        EffectName::WheelSlip,
        |p| p.wheel_slip.v_efficiency = 0.8,
        &[("v_efficiency", 0.8)],
    );
}
