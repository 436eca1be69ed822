//! The README's figures still come out of their commands: `phantom figures --check` re-runs the
//! cheap ones at a small budget (`PHANTOM_FIGURE_BUDGET=small`, benches in the dev profile) and
//! fails when a producer stops printing its block's shape (another header, other row labels,
//! another line count) or a marker names a command that fails. Every marker must parse, and a
//! figure is either checked here or named below as too slow, with the reason.
//! `tools/tests/readme_commands.rs` checks that every marker's cargo command names a package
//! and target that exist.
//!
//! `cargo test -p phantom_tools --test figures` (the first run builds the benches' dev targets).
#[path = "../../tests/support/venv.rs"]
mod venv;

use std::process::Command;

/// Figures whose `check:` runs here (seconds to a minute each once built).
const CHECKED: [&str; 9] = [
    "cloud",
    "grid",
    "bag",
    "sysid",
    "replay",
    "nmpc",
    "field_bench",
    "cycle",
    // 17 s: ten 40 s MuJoCo recordings made and identified by the debug `phantom sysid`.
    "sysid_beyond",
];
/// Figures with a `check:` command too slow for this test, and why (`phantom figures --check
/// NAME` runs one by hand).
const NOT_HERE: [(&str, &str); 7] = [
    // 4 s once phantom_train's dev bench target is built (minutes the first time).
    ("twin", "builds phantom_train's bench target"),
    // 50 s once built: twelve Stage II runs of 2,048 steps in a debug build.
    (
        "stage2_first_layer",
        "twelve Stage II runs of phantom_train",
    ),
    // 2–3 min: three 12 m MuJoCo rows driven in real time, after an install of the nodes.
    ("mujoco_rows", "three MuJoCo rows in real time"),
    // 2 min: three MuJoCo fields of 3 corridors in real time, after an install of the nodes.
    ("mujoco_field", "three MuJoCo fields in real time"),
    // Seconds once phantom-train is built (minutes the first time): the eight fixture scans.
    (
        "perception_train1",
        "builds phantom_train's phantom-train binary",
    ),
    (
        "perception_validation",
        "builds phantom_train's phantom-train binary",
    ),
    // 30 s once built: valgrind and qemu-aarch64 over the `cycles` example, built in release
    // for x86-64 and cross built for aarch64 (minutes the first time).
    ("robot_cycles", "a release and an aarch64 cross build"),
];

fn phantom(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_phantom"))
        .arg("figures")
        .args(args)
        .arg("--file")
        .arg(venv::repo().join("README.md"))
        .env("PHANTOM_PYTHON", venv::python())
        .output()
        .expect("run phantom figures")
}

/// Each figure's name and whether it has a `check:` command, from `phantom figures`' listing.
fn listed() -> Vec<(String, bool)> {
    let out = phantom(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut figures = vec![];
    for line in text.lines() {
        if !line.starts_with(' ') {
            figures.push((line.to_string(), false));
        } else if let Some(check) = line.trim().strip_prefix("check:") {
            if let Some(last) = figures.last_mut() {
                last.1 = check.trim() != "none" && !check.trim().starts_with("none:");
            }
        }
    }
    figures
}

#[test]
fn every_checkable_figure_is_checked_here_or_named_as_too_slow() {
    let figures = listed();
    assert!(figures.len() >= CHECKED.len(), "{figures:?}");
    for name in CHECKED.iter().chain(NOT_HERE.iter().map(|(n, _)| n)) {
        assert!(
            figures.iter().any(|(f, _)| f == name),
            "the README has no figure {name}: {figures:?}"
        );
    }
    for (name, checkable) in &figures {
        assert!(
            !checkable
                || CHECKED.contains(&name.as_str())
                || NOT_HERE.iter().any(|(n, _)| n == name),
            "figure {name} has a check: command; run it here (CHECKED) or say why not (NOT_HERE)"
        );
    }
}

#[test]
fn the_cheap_figures_print_blocks_of_their_shape() {
    let mut args = vec!["--check"];
    args.extend(CHECKED);
    let started = std::time::Instant::now();
    let out = phantom(&args);
    eprintln!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "phantom figures --check failed");
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in CHECKED {
        assert!(
            stdout.contains(&format!("figure {name}: ok")),
            "{name}: {stdout}"
        );
    }
    eprintln!("checked in {:.0} s", started.elapsed().as_secs_f64());
}

#[test]
fn a_producer_printing_another_shape_fails_the_check() {
    let dir = tempfile::tempdir().expect("tmp");
    let readme = dir.path().join("README.md");
    std::fs::write(
        &readme,
        "<!-- figure t\nrun: true\ncheck: printf '| task | n |\\n|---|---|\\n| row-change | 1 |\\n'\n-->\n\
         | task | n |\n|---|---|\n| under-canopy | 3 |\n<!-- /figure -->\n\
         <!-- figure gone\nrun: true\ncheck: cargo bench -p phantom_core --bench no_such_bench\n-->\n\
         ```\nx  1\n```\n<!-- /figure -->\n",
    )
    .expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
        .args(["figures", "--check", "--file"])
        .arg(&readme)
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("figure t: printed another shape") && stderr.contains("row-change"),
        "{stderr}"
    );
    assert!(
        stderr.contains("figure gone: `cargo bench -p phantom_core --bench no_such_bench` failed"),
        "{stderr}"
    );
}
