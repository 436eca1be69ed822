//! `phantom sysid` end to end: a bag recorded from a twin with a skid-steer's yaw gain, an
//! actuator lag and a pull to one side (plus odometry noise, dropped messages, timestamp
//! jitter, a long stop) is fitted starting from the ideal unicycle; the JSON report has exactly
//! the documented shape, the effects are found with their 95 % intervals, the 2 s pose error
//! drops ≥ 3×, the params file loads as `TwinParams` with the same intervals, and the plot is
//! written.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::{report_effect, sysid_report};
use phantom_bag::{BagWriter, WriterSettings};
use phantom_core::twin::{EffectName, Twin, TwinInput, TwinParams};
use phantom_msgs::{Header, Odometry, Point, Pose, Quaternion, Time, Twist, Vector3};

/// Deterministic noise without a dependency: xorshift64* and a sum of uniforms (≈ normal).
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self, sd: f64) -> f64 {
        sd * ((0..12).map(|_| self.uniform()).sum::<f64>() - 6.0)
    }
}

/// The truth used here and in the README example.
fn truth() -> TwinParams {
    let mut p = TwinParams {
        effects: vec![
            EffectName::OmegaGain,
            EffectName::YawBias,
            EffectName::FirstOrderLag,
        ],
        ..TwinParams::default()
    };
    p.omega_gain.gain = 0.7;
    p.yaw_bias.bias_rad_s = 0.05;
    p.first_order_lag.tau_v_s = 0.25;
    p.first_order_lag.tau_omega_s = 0.2;
    p
}

fn write_bag(path: &std::path::Path) {
    let t0: u64 = 1_700_000_000_000_000_000;
    let ms = 1_000_000u64;
    let mut rng = Noise(0x5eed);
    let mut w = BagWriter::create(path, WriterSettings::default()).expect("create bag");
    let mut twin = Twin::new(&truth()).expect("valid");
    let mut u = TwinInput::default();
    let mut hold = 0;
    let mut cmd = TwinInput::default();
    let mut next = None;
    for k in 0..3000u64 {
        let t = k as f64 * 0.02;
        if k % 5 == 0 {
            if hold == 0 {
                hold = 3 + (rng.uniform() * 12.0) as u32;
                u = if rng.uniform() < 0.15 {
                    TwinInput::default()
                } else {
                    TwinInput::new(-0.4 + 1.4 * rng.uniform(), -1.8 + 3.6 * rng.uniform())
                };
            }
            hold -= 1;
            let c = if (20.0..26.0).contains(&t) {
                TwinInput::default()
            } else {
                u
            };
            if rng.uniform() > 0.03 {
                let log = t0 + k * 20 * ms + (rng.uniform() * 2e6) as u64;
                let msg = Twist {
                    linear: Vector3 {
                        x: c.v_m_s,
                        ..Vector3::default()
                    },
                    angular: Vector3 {
                        z: c.omega_rad_s,
                        ..Vector3::default()
                    },
                };
                w.write("/cmd_vel", &msg, log, log).expect("write cmd");
                // The base acts from its next 20 ms tick.
                next = Some(c);
            }
        }
        let s = twin.step(cmd, 0.02);
        if let Some(c) = next.take() {
            cmd = c;
        }
        if rng.uniform() < 0.03 || (40.0..40.6).contains(&t) {
            continue;
        }
        let stamp = t0 + (k + 1) * 20 * ms;
        let jitter = (rng.normal(1.0) * 1e6) as i64;
        let th = s.theta_rad + rng.normal(0.003);
        let mut o = Odometry {
            header: Header {
                stamp: Time::from_nanos((stamp as i64 + jitter) as u64),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            ..Odometry::default()
        };
        o.pose.pose = Pose {
            position: Point {
                x: s.x_m + rng.normal(0.003),
                y: s.y_m + rng.normal(0.003),
                z: 0.0,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: (th / 2.0).sin(),
                w: (th / 2.0).cos(),
            },
        };
        o.twist.twist.linear.x = s.v_m_s + rng.normal(0.01);
        o.twist.twist.linear.y = rng.normal(0.01);
        o.twist.twist.angular.z = s.omega_rad_s + rng.normal(0.02);
        let log = stamp + 5 * ms + (rng.uniform() * 5e6) as u64;
        w.write("/dlio/odom_node/odom", &o, log, stamp)
            .expect("write odom");
    }
    w.finish().expect("finish bag");
}

/// `x` to three significant digits (the README's table).
fn sig3(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

/// One found parameter as the README's table writes it.
fn found(name: &str, value: f64) -> String {
    match name {
        "tau_v_s" => format!("τ_v {value:.3} s"),
        "tau_omega_s" => format!("τ_ω {value:.3} s"),
        "gain" => format!("gain {value:.3}"),
        "bias_rad_s" => format!("bias {} rad/s", sig3(value)),
        _ => format!("{name} {}", sig3(value)),
    }
}

/// The README's "Sysid" table (`phantom figures`): each effect as the fit added it, what it
/// found and the validation errors after it.
fn print_table(r: &serde_json::Value) {
    let errors = |e: &serde_json::Value| {
        ["v_rmse", "w_rmse", "pose_err"]
            .map(|k| e[k].as_f64().map_or_else(|| "—".into(), sig3))
            .join(" | ")
    };
    println!("| step | found | v RMSE m/s | ω RMSE rad/s | pose error at 2 s, m |");
    println!("|---|---|---|---|---|");
    println!("| before | — | {} |", errors(&r["error_before"]));
    for e in r["effects"].as_array().expect("effects") {
        let mut params: Vec<(&String, &serde_json::Value)> =
            e["params"].as_object().expect("params").iter().collect();
        // τ_v before τ_ω, as the README reads them.
        params.sort_by_key(|(k, _)| (k.as_str() != "tau_v_s", k.as_str()));
        let found: Vec<String> = params
            .iter()
            .filter_map(|(k, v)| v.as_f64().map(|v| found(k, v)))
            .collect();
        println!(
            "| + {} | {} | {} |",
            e["name"].as_str().unwrap_or("?"),
            found.join(", "),
            errors(&e["evidence"]["error_after"])
        );
    }
}

#[test]
fn sysid_cli_finds_the_effects_and_writes_report_params_and_plot() {
    let keep = std::env::var_os("PHANTOM_SYSID_DEMO_DIR").map(std::path::PathBuf::from);
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = keep.unwrap_or_else(|| tmp.path().to_path_buf());
    std::fs::create_dir_all(&dir).expect("dir");
    let bag = dir.join("sysid_demo.mcap");
    write_bag(&bag);
    let (json, yaml, png) = (
        dir.join("report.json"),
        dir.join("twin.yaml"),
        dir.join("trajectories.png"),
    );
    let (r, stderr) = sysid_report(
        &[
            bag.as_os_str(),
            "--out".as_ref(),
            yaml.as_os_str(),
            "--plot".as_ref(),
            png.as_os_str(),
        ],
        &json,
    );
    let keys: Vec<&str> = r
        .as_object()
        .expect("object")
        .keys()
        .map(String::as_str)
        .collect();
    let mut sorted = keys.clone();
    sorted.sort_unstable();
    assert_eq!(
        sorted,
        [
            "effects",
            "error_after",
            "error_before",
            "residual_white",
            "unexplained"
        ]
    );
    let vocab = [
        "delay",
        "first_order_lag",
        "yaw_gain",
        "yaw_bias",
        "lr_asymmetry",
        "speed_slip",
        "lateral_slip",
        "saturation",
        "rate_limit",
        "deadband",
        "world_force",
        "wheel_slip",
        "residual_terms",
    ];
    let names: Vec<&str> = r["effects"]
        .as_array()
        .expect("effects")
        .iter()
        .map(|e| e["name"].as_str().expect("name"))
        .collect();
    assert!(names.iter().all(|n| vocab.contains(n)), "{names:?}");
    for want in ["yaw_gain", "first_order_lag", "yaw_bias"] {
        assert!(names.contains(&want), "{want} not found in {names:?}");
    }
    let gain = report_effect(&r, "yaw_gain")
        .and_then(|e| e["params"]["gain"].as_f64())
        .expect("gain");
    assert!((gain - 0.7).abs() < 0.07, "gain {gain}");
    // Every parameter found has its 95 % interval, and the twin file the same range.
    for e in r["effects"].as_array().expect("effects") {
        for (k, v) in e["params"].as_object().expect("params") {
            let u = &e["uncertainty"][k];
            let (lo, hi) = (u["ci95"][0].as_f64(), u["ci95"][1].as_f64());
            assert!(
                u["value"] == *v && lo <= v.as_f64() && v.as_f64() <= hi,
                "{}.{k}: {u}",
                e["name"]
            );
            assert_eq!(u["method"], "block_bootstrap");
        }
    }
    let gain_ci = &report_effect(&r, "yaw_gain").expect("yaw_gain")["uncertainty"]["gain"]["ci95"];
    eprintln!("yaw gain {gain}, 95 % {gain_ci} (true 0.7)");
    for k in ["v_rmse", "w_rmse", "pose_err"] {
        assert!(
            r["error_before"][k].is_f64() && r["error_after"][k].is_f64(),
            "{k}"
        );
    }
    let (b, a) = (
        r["error_before"]["pose_err"].as_f64().expect("f64"),
        r["error_after"]["pose_err"].as_f64().expect("f64"),
    );
    assert!(b >= 3.0 * a, "pose error {b} -> {a}");
    let doc: serde_norway::Value =
        serde_norway::from_str(&std::fs::read_to_string(&yaml).expect("yaml")).expect("parses");
    let p: TwinParams =
        serde_norway::from_value(doc["twin"]["ros__parameters"].clone()).expect("TwinParams");
    assert_eq!(p.validate(), Ok(()));
    assert!(p.effects.contains(&EffectName::OmegaGain) && (p.omega_gain.gain - gain).abs() < 1e-12);
    let [lo, hi] = p
        .uncertainty
        .get(EffectName::OmegaGain, "gain")
        .expect("uncertainty.omega_gain.gain");
    let ci = |i: usize| gain_ci[i].as_f64().expect("f64");
    assert!(
        (lo - ci(0)).abs() < 1e-12 && (hi - ci(1)).abs() < 1e-12,
        "[{lo}, {hi}]"
    );
    if !stderr.contains("plot skipped") {
        let bytes = std::fs::read(&png).expect("png");
        assert_eq!(&bytes[1..4], b"PNG");
    }
    print_table(&r);
}
