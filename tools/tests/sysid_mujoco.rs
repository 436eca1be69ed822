//! `phantom sysid` on a bag from an independent physics engine: a MuJoCo four-wheel skid-steer
//! with wheel-ground contact (`tests/python/mujoco_skid_steer.py`, run with the venv that
//! `tests/setup_python.sh` creates; `PHANTOM_PYTHON` overrides). Nobody declares an effect; the
//! tool must find what the contact does to (v, ω) — a skid-steer turns slower than its wheels
//! say — and cut the 2 s pose error on validation data ≥ 3×. On three terrains (grass, asphalt,
//! granular ground), `--per-bag` identifies each bag alone and the twin file's range of the yaw
//! gain spans every bag's own estimate and interval.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::{python, repo, report_effect, sysid_report};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use phantom_core::twin::{EffectName, TwinParams};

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

/// The bag is made as `bags/sysid_grass.mcap` was (seed 1, `--field`; bags/README.md): the
/// same values each time, so the gain found must be the bundled bag's, within its interval.
#[test]
fn sysid_finds_the_skid_of_a_mujoco_skid_steer() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("mujoco.mcap");
    let gen = Command::new(python())
        .arg(repo().join("tests/python/mujoco_skid_steer.py"))
        .arg(&bag)
        .args(["1", "--field"])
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
    let [lo, hi] = common::GRASS_YAW_GAIN_CI95;
    assert!(
        (lo..=hi).contains(&gain),
        "yaw gain {gain}, the bundled bag's is in [{lo}, {hi}]"
    );
    let (b, a) = (
        r["error_before"]["pose_err"].as_f64().expect("f64"),
        r["error_after"]["pose_err"].as_f64().expect("f64"),
    );
    assert!(b >= 3.0 * a, "pose error {b} -> {a}");
}

/// 40 s on each of grass, asphalt and granular ground, identified one by one (`--per-bag`):
/// the twin carries a yaw gain, as every bag does alone, and its `uncertainty.omega_gain.gain`
/// holds each bag's own gain (`phantom sysid` on that bag alone) and interval, and the joint
/// value; no yaw deadband stands in for the spread of gains between the terrains (what a search
/// pooling them as one system may keep instead of a gain).
#[test]
fn per_bag_ranges_span_three_terrains() {
    let dir = tempfile::tempdir().expect("tempdir");
    let terrains = ["grass", "asphalt", "granular"];
    let bags: Vec<_> = (terrains.iter())
        .map(|t| dir.path().join(format!("{t}.mcap")))
        .collect();
    let gens: Vec<_> = (bags.iter().zip(terrains).enumerate())
        .map(|(i, (b, t))| spawn_bag(b, i as u32 + 1, t, 40))
        .collect();
    for g in gens {
        let out = g.wait_with_output().expect("python");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let yaml = dir.path().join("twin.yaml");
    let mut args: Vec<&std::ffi::OsStr> = bags.iter().map(|b| b.as_os_str()).collect();
    args.extend(["--per-bag".as_ref(), "--out".as_ref(), yaml.as_os_str()]);
    let (r, _) = sysid_report(&args, &dir.path().join("report.json"));
    let joint = report_effect(&r, "yaw_gain").expect("a yaw gain")["uncertainty"]["gain"].clone();
    assert_eq!(joint["method"], "block_bootstrap");
    let per_bag = r["per_bag"].as_array().expect("per_bag");
    assert_eq!(per_bag.len(), 3);
    let doc: serde_norway::Value =
        serde_norway::from_str(&std::fs::read_to_string(&yaml).expect("yaml")).expect("parses");
    let p: TwinParams =
        serde_norway::from_value(doc["twin"]["ros__parameters"].clone()).expect("TwinParams");
    assert_eq!(p.validate(), Ok(()));
    assert_eq!(joint["value"].as_f64(), Some(p.omega_gain.gain));
    let [lo, hi] = p
        .uncertainty
        .get(EffectName::OmegaGain, "gain")
        .expect("uncertainty.omega_gain.gain");
    let mut own_gains = vec![];
    for ((bag, b), t) in bags.iter().zip(per_bag).zip(terrains) {
        assert_eq!(b["bag"], bag.display().to_string());
        let (alone, _) = sysid_report(
            &[bag.as_os_str(), "--bootstrap".as_ref(), "0".as_ref()],
            &dir.path().join(format!("{t}.json")),
        );
        let own = report_effect(&alone, "yaw_gain")
            .and_then(|e| e["params"]["gain"].as_f64())
            .expect("each bag alone finds a yaw gain");
        let g = &b["effects"]["yaw_gain"]["gain"];
        let ci = |i: usize| g["ci95"][i].as_f64().expect("ci95");
        eprintln!(
            "{t}: alone {own:.4} (selects {}), with the union {} {}",
            b["selected"], g["value"], g["ci95"]
        );
        for x in [own, g["value"].as_f64().expect("value"), ci(0), ci(1)] {
            assert!(lo <= x && x <= hi, "{t}: {x} outside [{lo}, {hi}]");
        }
        own_gains.push(own);
    }
    eprintln!(
        "twin: {:?}, yaw gain {} in [{lo}, {hi}]",
        p.effects, p.omega_gain.gain
    );
    assert!(
        p.effects.contains(&EffectName::OmegaGain),
        "{:?}",
        p.effects
    );
    assert!(
        !p.effects.contains(&EffectName::Deadband) || p.deadband.omega_rad_s < 0.1,
        "a yaw deadband of {} rad/s in {:?}",
        p.deadband.omega_rad_s,
        p.effects
    );
    // Granular ground turns most readily.
    assert!(
        own_gains[2] > own_gains[0] && own_gains[2] > own_gains[1],
        "{own_gains:?}"
    );
}
