//! `phantom train …` and `phantom eval …` run `phantom-train` with the same arguments and
//! exit with its status; without it they say where it was looked for and how to get it.
use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;
use std::process::Command;

/// A stand-in `phantom-train` that prints its arguments and exits 3.
fn fake_train(dir: &Path) -> std::path::PathBuf {
    let exe = dir.join("phantom-train");
    std::fs::write(&exe, "#!/bin/sh\necho \"args: $*\"\nexit 3\n").expect("script");
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    exe
}

#[test]
fn train_and_eval_pass_their_arguments_and_status_through() {
    let dir = tempfile::tempdir().expect("tmp");
    let fake = fake_train(dir.path());
    for (args, want) in [
        (
            &["train", "stage1", "--bags", "a b.mcap", "--epochs", "1"][..],
            "args: stage1 --bags a b.mcap --epochs 1",
        ),
        (&["train", "--help"][..], "args: --help"),
        (
            &["eval", "--task", "row-change", "--json"][..],
            "args: eval --task row-change --json",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_phantom"))
            .args(args)
            .env("PHANTOM_TRAIN", &fake)
            .output()
            .expect("run phantom");
        assert_eq!(out.status.code(), Some(3), "{args:?}");
        assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), want);
    }
}

#[test]
fn without_phantom_train_the_error_says_where_it_looked() {
    // A copy of `phantom` alone in a folder, with a PATH that has no `phantom-train`.
    let dir = tempfile::tempdir().expect("tmp");
    let exe = dir.path().join("phantom");
    std::fs::copy(env!("CARGO_BIN_EXE_phantom"), &exe).expect("copy phantom");
    let out = Command::new(&exe)
        .args(["train", "stage2", "--help"])
        .env_remove("PHANTOM_TRAIN")
        .env("PATH", "/usr/bin:/bin")
        .output()
        .expect("run phantom");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("training is not installed here")
            && stderr.contains(
                &dir.path()
                    .canonicalize()
                    .expect("dir")
                    .display()
                    .to_string()
            )
            && stderr.contains("cargo build --release -p phantom_train"),
        "{stderr}"
    );
    let bad = Command::new(&exe)
        .args(["eval"])
        .env("PHANTOM_TRAIN", dir.path().join("nowhere"))
        .output()
        .expect("run phantom");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && stderr.contains("PHANTOM_TRAIN is"),
        "{stderr}"
    );
}
