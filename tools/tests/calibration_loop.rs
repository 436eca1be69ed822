//! The README's calibration loop ("The calibration loop"), run as written with small budgets:
//! field bag → `phantom sysid` → twin file → demonstrations by the calibrated NMPC in it →
//! Stage I → Stage II in it → `phantom eval` of the bundled and the retrained model. The
//! `phantom sysid` and `phantom sim` lines run through the tools' library (the same functions
//! the `phantom` binary calls), the training lines through the built `phantom-train` (the
//! workspace's tests build it; see `common::exe`).
//!
//! What it shows: the twin file carries what the bag says (this robot turns at a fraction of
//! the commanded yaw rate), the demonstrations and the training run in it, and the evaluation
//! sees it: the bundled model, trained in the default twin, loses much of its success there,
//! and the model the loop retrains there wins it back.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[derive(Parser)]
struct SysidCli {
    #[command(flatten)]
    args: phantom_tools::sysid_cmd::SysidArgs,
}

#[derive(Parser)]
struct SimCli {
    #[command(flatten)]
    args: phantom_tools::sim_cmd::SimArgs,
}

/// `line`'s words with the budget flags set: `--flag value` replaced, or appended.
fn with_budget(line: &str, budget: &[(&str, &str)]) -> Vec<String> {
    let mut words: Vec<String> = line.split_whitespace().map(String::from).collect();
    for (flag, value) in budget {
        match words.iter().position(|w| w == flag) {
            Some(i) => words[i + 1] = (*value).into(),
            None => words.extend([(*flag).into(), (*value).into()]),
        }
    }
    words
}

/// Runs `f` with `dir` as the working directory (the lines' relative paths are the README's).
fn in_dir(dir: &Path, line: &str, f: impl FnOnce() -> anyhow::Result<()>) -> String {
    let back = std::env::current_dir().expect("cwd");
    std::env::set_current_dir(dir).expect("cd");
    let r = f();
    std::env::set_current_dir(back).expect("cd back");
    r.unwrap_or_else(|e| panic!("`{line}`: {e:#}"));
    String::new()
}

/// Runs one README line in `dir`; returns its stdout.
fn run_line(dir: &Path, line: &str) -> String {
    let sub = line.split_whitespace().nth(1).expect("a subcommand");
    match sub {
        "sysid" => {
            let words = with_budget(line, &[("--bootstrap", "8")]);
            let cli = SysidCli::parse_from(&words[1..]);
            in_dir(dir, line, || phantom_tools::sysid_cmd::run(cli.args))
        }
        "sim" => {
            // Four demonstrations, one per expert configuration, each to its goal.
            let words = with_budget(line, &[("--episodes", "4")]);
            let cli = SimCli::parse_from(&words[1..]);
            in_dir(dir, line, || phantom_tools::sim_cmd::run(cli.args))
        }
        "train" | "eval" => {
            let budget: &[(&str, &str)] = match line.split_whitespace().nth(2) {
                Some("stage1") => &[],
                // The smallest budget at which the retrained model is well above the bundled
                // one in the calibrated twin (release: 0.75 against 0.48 over 64 episodes at
                // 262,144 steps; 0.98 at 524,288; 0.125 at 131,072). `phantom_train` builds
                // optimised in the test profile (Cargo.toml), ≈ 3,500 env-steps/s.
                Some("stage2") => &[("--total-timesteps", "262144")],
                _ => &[("--episodes", "64")],
            };
            let words = with_budget(line, budget);
            let args = if sub == "train" {
                &words[2..]
            } else {
                &words[1..]
            };
            let out = Command::new(common::exe("phantom-train"))
                .current_dir(dir)
                .args(args)
                .output()
                .expect("run phantom-train");
            assert!(
                out.status.success(),
                "`{line}` failed:\n{}\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            String::from_utf8(out.stdout).expect("utf-8")
        }
        other => panic!("the loop's block runs phantom sysid|sim|train|eval, found `{other}`"),
    }
}

fn success(json: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_str(json.trim()).expect("eval --json");
    v["success_rate"].as_f64().expect("success_rate")
}

#[test]
fn the_readme_loop_runs_from_a_bag_to_an_evaluation_in_its_twin() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let block = readme
        .split("\n### The calibration loop\n")
        .nth(1)
        .and_then(|s| s.split("```sh\n").nth(1))
        .and_then(|b| b.split("\n```").next())
        .expect("the README has a \"The calibration loop\" section with a ```sh block");
    let lines: Vec<&str> = block
        .lines()
        .filter(|l| l.starts_with("phantom "))
        .collect();
    assert!(lines.len() >= 6, "{block}");
    let dir = tempfile::tempdir().expect("tmp");
    for d in ["bags", "models", "params"] {
        std::os::unix::fs::symlink(repo().join(d), dir.path().join(d)).expect("symlink");
    }
    let mut evals = Vec::new();
    for line in &lines {
        let t = std::time::Instant::now();
        let out = run_line(dir.path(), line);
        eprintln!(
            "{line}  ({:.1} s) {}",
            t.elapsed().as_secs_f64(),
            out.trim()
        );
        if line.starts_with("phantom eval") {
            evals.push((line.to_string(), success(&out)));
        }
    }
    // The twin file carries the bag's robot: a yaw gain well below the default twin's 0.7
    // (0.36), with an interval around it.
    let twin = std::fs::read_to_string(dir.path().join("twin_grass.yaml")).expect("twin file");
    let p = phantom_core::twin::TwinParams::from_params_file(&twin).expect("valid twin file");
    assert!(p.omega_gain.gain < 0.5, "{twin}");
    assert!(twin.contains("uncertainty:"), "{twin}");
    assert!(dir.path().join("nmpc_grass.mcap").exists());
    assert!(dir.path().join("waypoint_grass/encoder.onnx").exists());
    // The evaluation runs in that twin: the bundled model, at home in the default twin, loses
    // much of its success in the calibrated one (0.99 → 0.61 over 200 episodes).
    let at = |model: &str, calibrated: bool| {
        evals
            .iter()
            .find(|(l, _)| l.contains(model) && l.contains("--twin") == calibrated)
            .map(|(_, s)| *s)
            .unwrap_or_else(|| panic!("no eval of {model} (calibrated {calibrated}): {evals:?}"))
    };
    let (home, calibrated) = (at("models/waypoint ", false), at("models/waypoint ", true));
    assert!(
        home - calibrated >= 0.2,
        "bundled model: {home} in the default twin, {calibrated} in the calibrated one"
    );
    // The loop's point: the model retrained in the calibrated twin drives that robot better
    // than the bundled one does.
    let retrained = at("waypoint_grass", true);
    assert!(
        retrained >= calibrated + 0.15,
        "retrained in the calibrated twin: {retrained}; bundled there: {calibrated}"
    );
}
