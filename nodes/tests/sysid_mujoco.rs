//! `phantom sysid` on a bag from an independent physics engine: a MuJoCo four-wheel skid-steer
//! with wheel-ground contact (`tests/python/mujoco_skid_steer.py`, run with the venv that
//! `tests/setup_python.sh` creates; `PHANTOM_PYTHON` overrides). Nobody declares an effect; the
//! tool must find what the contact does to (v, ω) — a skid-steer turns slower than its wheels
//! say — and cut the 2 s pose error on validation data ≥ 3×. On two terrains (grass and
//! granular ground), `--per-bag` fits each bag alone and the twin file's range of the yaw gain
//! spans both bags' estimates and intervals.
mod common;

use common::{python, repo, report_effect, sysid_report};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use phantom_core::twin::{EffectName, TwinParams};
use serde_json::Value;

/// Starts the MuJoCo skid-steer writing `bag` on `terrain` for `duration_s`.
fn spawn_bag(bag: &Path, seed: u32, terrain: &str, duration_s: u32) -> Child {
    Command::new(python())
        .arg(repo().join("tests/python/mujoco_skid_steer.py"))
        .arg(bag)
        .arg(seed.to_string())
        .args(["--terrain", terrain, "--duration", &duration_s.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run python")
}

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
    let (r, _) = sysid_report(&[&bag], &dir.path().join("report.json"));
    let gain = report_effect(&r, "yaw_gain")
        .and_then(|e| e["params"]["gain"].as_f64())
        .expect("a yaw gain is found");
    assert!(gain > 0.0 && gain < 0.9, "yaw gain {gain}");
    let (b, a) = (
        r["error_before"]["pose_err"].as_f64().expect("f64"),
        r["error_after"]["pose_err"].as_f64().expect("f64"),
    );
    assert!(b >= 3.0 * a, "pose error {b} -> {a}");
}

/// 40 s on grass and 40 s on granular ground, fitted jointly and each alone: the granular bag
/// turns more readily (a larger yaw gain), and the twin file's `uncertainty.omega_gain.gain`
/// holds the joint value and both bags' values and 95 % intervals.
#[test]
fn per_bag_ranges_span_two_terrains() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bags = [
        dir.path().join("grass.mcap"),
        dir.path().join("granular.mcap"),
    ];
    let gens = [
        spawn_bag(&bags[0], 1, "grass", 40),
        spawn_bag(&bags[1], 2, "granular", 40),
    ];
    for g in gens {
        let out = g.wait_with_output().expect("python");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let yaml = dir.path().join("twin.yaml");
    let mut args = vec![bags[0].as_os_str(), bags[1].as_os_str()];
    args.extend(["--per-bag".as_ref(), "--out".as_ref(), yaml.as_os_str()]);
    let (r, _) = sysid_report(&args, &dir.path().join("report.json"));
    let joint = report_effect(&r, "yaw_gain").expect("a yaw gain")["uncertainty"]["gain"].clone();
    let per_bag = r["per_bag"].as_array().expect("per_bag");
    assert_eq!(per_bag.len(), 2);
    let gain_of = |b: &Value| {
        let g = &b["effects"]["yaw_gain"]["gain"];
        let ci = |i: usize| g["ci95"][i].as_f64().expect("ci95");
        (g["value"].as_f64().expect("value"), [ci(0), ci(1)])
    };
    let (grass, granular) = (gain_of(&per_bag[0]), gain_of(&per_bag[1]));
    assert_eq!(per_bag[0]["bag"], bags[0].display().to_string());
    assert_eq!(joint["method"], "block_bootstrap");
    let doc: serde_norway::Value =
        serde_norway::from_str(&std::fs::read_to_string(&yaml).expect("yaml")).expect("parses");
    let p: TwinParams =
        serde_norway::from_value(doc["twin"]["ros__parameters"].clone()).expect("TwinParams");
    assert_eq!(p.validate(), Ok(()));
    let [lo, hi] = p
        .uncertainty
        .get(EffectName::OmegaGain, "gain")
        .expect("uncertainty.omega_gain.gain");
    eprintln!(
        "yaw gain: joint {} {}, grass alone {grass:?}, granular alone {granular:?}, twin range [{lo}, {hi}]",
        joint["value"], joint["ci95"]
    );
    assert!(
        granular.0 > grass.0,
        "grass {grass:?}, granular {granular:?}"
    );
    for x in [grass.0, granular.0, p.omega_gain.gain]
        .into_iter()
        .chain(grass.1)
        .chain(granular.1)
    {
        assert!(lo <= x && x <= hi, "{x} outside [{lo}, {hi}]");
    }
    assert_eq!(joint["value"].as_f64(), Some(p.omega_gain.gain));
}
