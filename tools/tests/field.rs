//! The field node's pipeline driven over whole fields in the twin with the bundled models
//! (`under_canopy`, `row_change_vq`): `phantom demo` (no arguments: `--task field`) joins the
//! rows by row changes without placing the robot, and its replay reproduces every command; right row changes,
//! driven by the left-trained model through the mirrored command path, succeed as often as
//! left ones, inside the experts' support.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::repo;
use std::process::Command;

use phantom_bag::{BagReader, Filter};
use phantom_msgs::Odometry;
use serde_json::Value;

fn phantom(args: &[&str]) -> (String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .current_dir(repo())
        .args(args)
        .output()
        .expect("phantom");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(
        out.status.success(),
        "phantom {args:?} failed:\n{stdout}\n{stderr}"
    );
    (stdout, stderr)
}

/// The largest distance between consecutive odometry poses in `bag`, m, and their count.
fn largest_odometry_step_m(bag: &std::path::Path) -> (f64, usize) {
    let reader = BagReader::open(bag).expect("the demo's bag opens");
    let mut last: Option<(f64, f64)> = None;
    let (mut largest, mut n) = (0.0_f64, 0);
    for m in reader
        .messages(Filter::topics(["/dlio/odom_node/odom"]))
        .expect("odometry")
    {
        let odom = m
            .expect("a whole message")
            .decode::<Odometry>()
            .expect("odometry");
        let p = odom.pose.pose.position;
        if let Some((x, y)) = last {
            largest = largest.max((p.x - x).hypot(p.y - y));
        }
        last = Some((p.x, p.y));
        n += 1;
    }
    (largest, n)
}

/// The README's first command: `phantom demo` with no arguments is the whole field.
#[test]
fn the_demo_drives_three_rows_joined_by_row_changes_and_replays_them_bit_for_bit() {
    let dir_guard = common::TestDir::new("field-demo");
    let out_dir = dir_guard.path().join("out");
    let out_text = out_dir.display().to_string();
    let (stdout, stderr) = phantom(&["demo", "--out-dir", &out_text]);
    // One left and one right row change, no person needed, the last row's end reached.
    assert!(
        stdout.contains("field: 3 of 3 rows finished (done)")
            && stdout.contains("0 interventions")
            && stdout.contains("row changes left 1/1, right 1/1"),
        "{stdout}"
    );
    for e in [
        "row 0: end at",
        "row 1: entered at",
        "row 2: entered at",
        "done: the last row",
    ] {
        assert!(stdout.contains(e), "no `{e}`:\n{stdout}");
    }
    let report: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report/report.json")).expect("report"))
            .expect("json");
    let lc = &report["live_check"];
    assert!(lc["statuses"].as_u64().unwrap_or(0) > 500, "{lc}");
    assert_eq!(lc["cmd_mismatches"], 0, "{lc}\n{stderr}");
    assert_eq!(lc["grid_stamp_mismatches"], 0, "{lc}");
    let ag = &report["agreement"];
    assert_eq!(ag["identical"], ag["pairs"], "{ag}");
    // One continuous drive: nothing placed between the rows. At 50 Hz and under 1 m/s a pose
    // moves 2 cm a sample; placing the robot at the next row would jump ≥ the 0.76 m spacing.
    let (step, poses) = largest_odometry_step_m(&out_dir.join("demo.mcap"));
    assert!(poses > 1000, "{poses} odometry poses");
    assert!(
        step <= 0.5,
        "the robot jumped {step:.2} m between two odometry poses"
    );
    for f in [
        "demo.mcap",
        "replay.mcap",
        "report/field.png",
        "report/report.html",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let html = std::fs::read_to_string(out_dir.join("report/report.html")).expect("html");
    assert!(
        html.contains("field.png"),
        "the report does not show the field drive"
    );
}

#[test]
fn a_drive_with_an_intervention_replays_with_its_resume_bit_for_bit() {
    // A randomized field with rows curved beyond the training's (seed 100, end slope up to
    // ±0.4): LPC-Occupancy drifts into a row after a turn, the recovery does not clear it, a
    // person puts the robot back and resumes (/phantom/resume in the bag). The default
    // Phantom drives this field with no intervention, so the rows' model is set here.
    let dir_guard = common::TestDir::new("field-intervention");
    let out_dir = dir_guard.path().join("out");
    let out_text = out_dir.display().to_string();
    let params = dir_guard.path().join("field_lpc_occupancy.yaml");
    std::fs::write(
        &params,
        "field:\n  ros__parameters:\n    under_canopy_model_dir: under_canopy\n",
    )
    .expect("params");
    let params_text = params.display().to_string();
    let (stdout, stderr) = phantom(&[
        "demo",
        "--params",
        &params_text,
        "--task",
        "field",
        "--randomize",
        "--seed",
        "100",
        "--rows",
        "4",
        "--row-length-m",
        "20",
        "--max-curvature-per-m",
        "0.02",
        "--out-dir",
        &out_text,
    ]);
    assert!(
        stdout.contains("field: 4 of 4 rows finished (done)") && stdout.contains("INTERVENTION"),
        "{stdout}"
    );
    assert!(stdout.contains("a person resumes: put back"), "{stdout}");
    let report: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report/report.json")).expect("report"))
            .expect("json");
    assert_eq!(
        report["live_check"]["cmd_mismatches"], 0,
        "{report}\n{stderr}"
    );
    let ag = &report["agreement"];
    assert_eq!(ag["identical"], ag["pairs"], "{ag}");
    // The replayed statuses count the intervention as the live ones did.
    let (echo, _) = phantom(&[
        "bag",
        "echo",
        &out_dir.join("replay.mcap").display().to_string(),
        "--topic",
        "/phantom/replay/status",
        "--json",
    ]);
    let last: Value = serde_json::from_str(echo.lines().last().unwrap_or_default()).expect("json");
    let status: Value =
        serde_json::from_str(last["msg"]["data"].as_str().unwrap_or_default()).expect("status");
    assert_eq!(status["field"]["phase"], "done", "{status}");
    assert!(
        status["field"]["interventions"].as_u64().unwrap_or(0) >= 1,
        "{status}"
    );
}

#[test]
fn right_row_changes_through_the_mirror_succeed_at_the_left_ones_rate_inside_the_support() {
    // 40 seeded two-row fields (spacing 0.70–0.82 m, curvature, gaps, clutter), the first
    // turn alternating: 20 row changes each way through the same pipeline.
    let (stdout, _) = phantom(&[
        "demo",
        "--task",
        "field",
        "--fields",
        "40",
        "--rows",
        "2",
        "--row-length-m",
        "8",
        "--max-curvature-per-m",
        "0.015",
        "--json",
    ]);
    let b: Value = serde_json::from_str(stdout.lines().last().unwrap_or_default()).expect("json");
    let (left, right) = (&b["row_change_left"], &b["row_change_right"]);
    assert_eq!(
        (left[1].as_u64(), right[1].as_u64()),
        (Some(20), Some(20)),
        "{b}"
    );
    let rate = |k: &str| b[k].as_f64().unwrap_or(0.0);
    let (l, r) = (
        rate("row_change_success_left"),
        rate("row_change_success_right"),
    );
    eprintln!("row changes: left {l:.3} ({left}), right {r:.3} ({right}); {b}");
    assert!(l >= 0.9 && r >= 0.9, "left {l}, right {r}: {b}");
    assert!((l - r).abs() <= 0.1, "left {l}, right {r}: {b}");
    // The thesis' bound for a VQ-LPC model: ≤ 0.7 % of its commands out of the support.
    assert!(rate("ood_rate_row_change") <= 0.007, "{b}");
    assert!(
        b["ood_rate_row_change"].is_number(),
        "no row-change command judged: {b}"
    );
}
