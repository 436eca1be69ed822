//! The aarch64 build runs: `phantom --version`, `phantom self-check` and `phantom replay` of a
//! bag under `qemu-aarch64`, and the replay reproduces, tick for tick, the commands that the
//! x86-64 pipeline computed in this process and wrote into the bag as the "recorded node".
//!
//! The aarch64 `phantom` is `$PHANTOM_AARCH64_BIN` if set (e.g. the release binary of
//! `deploy/install.sh --target`), else a debug cross build of only the `phantom` binary into
//! target/cross, from this tree (cargo rebuilds what changed; minutes the first time, on a
//! fresh CI machine, where tests/run.sh has installed qemu-user, the cross gcc and the rustup
//! target). Without qemu-aarch64 or the cross toolchain the tests say why and pass.
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

#[path = "support/synthetic_run.rs"]
mod synthetic_run;

use common::repo;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use synthetic_run::{fixture, write_bag, BagSpec};

const TRIPLE: &str = "aarch64-unknown-linux-gnu";

fn on_path(exe: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {exe}"))
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The aarch64 `phantom`, or why there is none.
fn aarch64_phantom() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("PHANTOM_AARCH64_BIN") {
        return Ok(PathBuf::from(p));
    }
    if !on_path("aarch64-linux-gnu-gcc") {
        return Err("aarch64-linux-gnu-gcc missing (apt-get install gcc-aarch64-linux-gnu)".into());
    }
    let installed = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| format!("rustup: {e}"))?;
    if !String::from_utf8_lossy(&installed.stdout).contains(TRIPLE) {
        return Err(format!("rustup target {TRIPLE} not installed"));
    }
    // Its own target dir: the test's cargo must not wait on (or invalidate) the outer build.
    let cross_dir = repo().join("target/cross");
    let status = Command::new(env!("CARGO"))
        .current_dir(repo())
        .args([
            "build",
            "--locked",
            "-p",
            "phantom_tools",
            "--bin",
            "phantom",
            "--target",
            TRIPLE,
        ])
        .env("CARGO_TARGET_DIR", &cross_dir)
        .env(
            "CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER",
            "aarch64-linux-gnu-gcc",
        )
        .env("CC_aarch64_unknown_linux_gnu", "aarch64-linux-gnu-gcc")
        .env("AR_aarch64_unknown_linux_gnu", "aarch64-linux-gnu-ar")
        .status()
        .map_err(|e| format!("cargo: {e}"))?;
    assert!(status.success(), "the aarch64 cross build failed");
    Ok(cross_dir.join(TRIPLE).join("debug/phantom"))
}

/// Runs the aarch64 binary under qemu, with the Debian cross sysroot as its root for the
/// dynamic loader and libc.
fn qemu(exe: &Path, args: &[&str]) -> Output {
    Command::new("qemu-aarch64")
        .args(["-L", "/usr/aarch64-linux-gnu"])
        .arg(exe)
        .args(args)
        .output()
        .expect("run qemu-aarch64")
}

fn ok(what: &str, o: &Output) -> String {
    assert!(
        o.status.success(),
        "{what} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The aarch64 binary to test, or `None` (with the reason printed) when this machine cannot
/// run or build one.
fn runnable_aarch64() -> Option<PathBuf> {
    // tests/run.sh installs qemu-user, the cross gcc and the rustup target, so a missing piece
    // is a failure; skipping needs an explicit PHANTOM_SKIP_AARCH64=1 (a test that silently
    // passes without running would prove nothing).
    let skip = std::env::var_os("PHANTOM_SKIP_AARCH64").is_some();
    let why = if !on_path("qemu-aarch64") {
        "qemu-aarch64 not installed (apt-get install qemu-user)".to_owned()
    } else {
        match aarch64_phantom() {
            Ok(p) => return Some(p),
            Err(why) => format!("no aarch64 build: {why}"),
        }
    };
    assert!(skip, "{why} (set PHANTOM_SKIP_AARCH64=1 to skip)");
    eprintln!("SKIPPED (PHANTOM_SKIP_AARCH64): {why}");
    None
}

#[test]
fn aarch64_binary_runs_under_qemu() {
    let Some(exe) = runnable_aarch64() else {
        return;
    };
    let file = Command::new("file").arg(&exe).output();
    if let Ok(f) = file {
        let text = String::from_utf8_lossy(&f.stdout);
        assert!(
            text.contains("aarch64") || text.contains("ARM"),
            "{}: {text}",
            exe.display()
        );
    }
    eprintln!("aarch64 phantom: {}", exe.display());

    let version = ok("--version", &qemu(&exe, &["--version"]));
    assert_eq!(
        version.trim(),
        format!("phantom {}", env!("CARGO_PKG_VERSION"))
    );
    let check = ok("self-check", &qemu(&exe, &["self-check"]));
    let native = ok(
        "native self-check",
        &Command::new(env!("CARGO_BIN_EXE_phantom"))
            .arg("self-check")
            .output()
            .expect("native self-check"),
    );
    assert_eq!(
        check, native,
        "self-check prints differ between aarch64 and x86-64"
    );
}

/// The robot's package does not train: its `phantom train` and `phantom eval` say so and how
/// to get training on a workstation, and fail.
#[test]
fn aarch64_phantom_says_training_is_not_on_the_robot() {
    let Some(exe) = runnable_aarch64() else {
        return;
    };
    for args in [&["train", "stage2", "--help"][..], &["eval", "--help"][..]] {
        let out = qemu(&exe, args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded on the robot");
        assert!(
            stderr.contains("training is not installed here") && stderr.contains("phantom-train"),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn aarch64_replay_gives_the_x86_64_commands() {
    let Some(exe) = runnable_aarch64() else {
        return;
    };

    // A bag whose /cmd_vel and /phantom/status are what the x86-64 pipeline computed here.
    let dir = tempfile::tempdir().expect("tmp");
    let f = fixture();
    let models = dir.path().join("models");
    std::fs::create_dir_all(&models).expect("models dir");
    std::fs::write(models.join("encoder.onnx"), f.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), f.decoder_bytes()).expect("decoder");
    let bag = dir.path().join("run.mcap");
    write_bag(
        &bag,
        &BagSpec {
            seconds: 3,
            with_imu: true,
            with_live: true,
            cloud_gap_ms: None,
        },
    );
    let mut reports = Vec::new();
    for (arch, out) in [("aarch64", "arm"), ("x86_64", "x86")] {
        let report = dir.path().join(format!("report_{out}"));
        let bag_out = dir.path().join(format!("{out}.mcap"));
        let args: Vec<String> = [
            "replay".into(),
            bag.display().to_string(),
            "--node".into(),
            "under_canopy".into(),
            "--model".into(),
            models.display().to_string(),
            "--out".into(),
            bag_out.display().to_string(),
            "--report".into(),
            report.display().to_string(),
        ]
        .into();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = if arch == "aarch64" {
            qemu(&exe, &args)
        } else {
            Command::new(env!("CARGO_BIN_EXE_phantom"))
                .args(&args)
                .output()
                .expect("native replay")
        };
        ok(&format!("{arch} replay"), &o);
        let r: Value = serde_json::from_slice(
            &std::fs::read(report.join("report.json")).expect("report.json"),
        )
        .expect("json");
        reports.push(r);
    }
    // Each replay against the recorded (x86-64, in-process) commands: all 30 ticks paired and
    // equal. Different SIMD kernels (NEON vs AVX) may round the last bit differently, so
    // aarch64 is held to 1e-6 m/s, x86-64 to bit identity.
    for (r, arch) in reports.iter().zip(["aarch64", "x86_64"]) {
        let ag = &r["agreement"];
        eprintln!("{arch}: {ag}");
        assert_eq!(ag["pairs"], 30, "{arch}: {r:#}");
        assert!(
            ag["rmse_v_m_s"].as_f64().expect("rmse") <= 1e-6,
            "{arch}: {ag}"
        );
        assert!(
            ag["rmse_omega_rad_s"].as_f64().unwrap_or(f64::NAN) <= 1e-6,
            "{arch}: {ag}"
        );
    }
    assert_eq!(reports[1]["agreement"]["identical"], 30);
}
