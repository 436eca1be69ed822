//! `phantom demo` end to end (with known-weight models, so it does not depend on training): it
//! drives the twin, records, replays its own recording, and the replay reproduces every
//! command it recorded; the report and the bags are where it says.
mod common;

use common::repo;
use std::process::Command;

use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::Variant;
use serde_json::Value;

#[test]
fn demo_drives_records_replays_and_reports() {
    let dir_guard = common::TestDir::new("demo-test");
    let dir = dir_guard.path().to_path_buf();
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("dir");
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 11);
    std::fs::write(models.join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        "under_canopy:\n  ros__parameters:\n    variant: lpc\n",
    )
    .expect("params");
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .current_dir(repo())
        .args(["demo", "--rows", "1", "--max-row-s", "4", "--params"])
        .arg(&params)
        .arg("--model")
        .arg(&models)
        .arg("--out-dir")
        .arg(dir.join("out"))
        .output()
        .expect("phantom demo");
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
    for f in [
        "out/demo.mcap",
        "out/replay.mcap",
        "out/report/report.html",
        "out/report/v.png",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
}
