//! `phantom demo` end to end (with known-weight models, so it does not depend on training): it
//! drives the twin, records, replays its own recording, and the replay reproduces every
//! command it recorded; the report and the bags are where it says. For both tasks: down a
//! row (`under_canopy`) and one row change (`row_change`, whose route the first odometry pose
//! fixes).
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::repo;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Task, Variant};
use serde_json::Value;

/// Writes `fixture`'s models and a params file for `node` (LPC, the default grid).
fn write_inputs(dir: &Path, node: &str, fixture: &Fixture) -> (PathBuf, PathBuf) {
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("dir");
    std::fs::write(models.join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        format!("{node}:\n  ros__parameters:\n    variant: lpc\n"),
    )
    .expect("params");
    (models, params)
}

fn demo(dir: &Path, models: &Path, params: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phantom"))
        .current_dir(repo())
        .arg("demo")
        .args(args)
        .args(["--max-row-s", "4", "--params"])
        .arg(params)
        .arg("--model")
        .arg(models)
        .arg("--out-dir")
        .arg(dir.join("out"))
        .output()
        .expect("phantom demo")
}

/// The demo succeeded, drove row 0, and its replay reproduced every recorded command.
fn assert_replayed_bit_for_bit(dir: &Path, out: &Output) {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "demo failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("row 0: "), "{stdout}");
    assert!(stdout.contains("report.html"), "{stdout}");
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/report/report.json")).expect("report"))
            .expect("json");
    let lc = &report["live_check"];
    assert!(lc["statuses"].as_u64().unwrap_or(0) >= 35, "{lc}");
    assert_eq!(lc["grid_stamp_mismatches"], 0, "{lc}");
    assert_eq!(lc["cmd_mismatches"], 0, "{lc}");
}

#[test]
fn demo_drives_records_replays_and_reports() {
    let dir_guard = common::TestDir::new("demo-test");
    let dir = dir_guard.path().to_path_buf();
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 11);
    let (models, params) = write_inputs(&dir, "under_canopy", &fixture);
    // Two rows: the replay runs the whole bag through one pipeline, so the demo must too.
    let out = demo(
        &dir,
        &models,
        &params,
        &["--task", "under-canopy", "--rows", "2"],
    );
    assert_replayed_bit_for_bit(&dir, &out);
    for f in [
        "out/demo.mcap",
        "out/replay.mcap",
        "out/report/report.html",
        "out/report/v.png",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
}

#[test]
fn the_row_change_demo_replays_its_maneuver_bit_for_bit() {
    let dir_guard = common::TestDir::new("demo-rc-test");
    let dir = dir_guard.path().to_path_buf();
    // Known weights with the row change's observation (grid + route waypoint).
    let fixture = Fixture::for_task(
        Task::ROW_CHANGE,
        Variant::Lpc,
        false,
        &FixtureSizes::realistic(),
        12,
    );
    let (models, params) = write_inputs(&dir, "row_change", &fixture);
    let out = demo(&dir, &models, &params, &["--task", "row-change"]);
    assert_replayed_bit_for_bit(&dir, &out);
    // More than one maneuver per bag is refused with the reason.
    let out = demo(
        &dir,
        &models,
        &params,
        &["--task", "row-change", "--rows", "2"],
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("one maneuver"), "{stderr}");
}
