//! `phantom sysid` on a bag from an independent physics engine: a MuJoCo four-wheel skid-steer
//! with wheel-ground contact (`tests/python/mujoco_skid_steer.py`, run with the venv that
//! `tests/setup_python.sh` creates; `PHANTOM_PYTHON` overrides). Nobody declares an effect; the
//! tool must find what the contact does to (v, ω) — a skid-steer turns slower than its wheels
//! say — and cut the 2 s pose error on validation data ≥ 3×.
mod common;

use common::{python, repo};
use std::process::Command;

use serde_json::Value;

#[test]
fn sysid_finds_the_skid_of_a_mujoco_skid_steer() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("mujoco.mcap");
    let gen = Command::new(python())
        .arg(repo().join("tests/python/mujoco_skid_steer.py"))
        .arg(&bag)
        .output()
        .expect("run python");
    assert!(
        gen.status.success(),
        "{}",
        String::from_utf8_lossy(&gen.stderr)
    );
    let json = dir.path().join("report.json");
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .arg("sysid")
        .arg(&bag)
        .arg("--json")
        .arg(&json)
        .output()
        .expect("run phantom");
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stderr}");
    assert!(out.status.success(), "{stderr}");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("report")).expect("json");
    let effects = r["effects"].as_array().expect("effects");
    let gain = effects
        .iter()
        .find(|e| e["name"] == "yaw_gain")
        .and_then(|e| e["params"]["gain"].as_f64())
        .expect("a yaw gain is found");
    assert!(gain > 0.0 && gain < 0.9, "yaw gain {gain}");
    let (b, a) = (
        r["error_before"]["pose_err"].as_f64().expect("f64"),
        r["error_after"]["pose_err"].as_f64().expect("f64"),
    );
    assert!(b >= 3.0 * a, "pose error {b} -> {a}");
}
