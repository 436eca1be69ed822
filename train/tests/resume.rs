//! `phantom train stage2 --resume`: a run interrupted after a checkpoint continues from it —
//! the iterations before it kept, the learning-rate schedule where it was, a model at the end
//! — deterministically, and a checkpoint of another run, or none, is refused with the reason.
mod common;

use clap::Parser;
use phantom_train::controller::Variant;
use phantom_train::ppo::{self, Stage2Args, CHECKPOINT_EVERY};

fn args(ctrl: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Stage2Args {
    let total = (2 * CHECKPOINT_EVERY * 4 * 8).to_string();
    let mut argv = vec![
        "stage2",
        "--task",
        "waypoint",
        "--controller",
        ctrl.to_str().unwrap_or_default(),
        "--out",
        out.to_str().unwrap_or_default(),
        "--total-timesteps",
        &total,
        "--num-envs",
        "4",
        "--num-steps",
        "8",
        "--update-epochs",
        "1",
        "--seed",
        "7",
    ];
    argv.extend_from_slice(extra);
    Stage2Args::parse_from(argv)
}

fn metrics(dir: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect()
}

#[test]
fn an_interrupted_run_resumes_from_its_checkpoint() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ctrl = tmp.path().join("ctrl");
    common::write_controller(&ctrl, Variant::Lpc);
    let whole = tmp.path().join("whole");
    ppo::run(&args(&ctrl, &whole, &[])).expect("uninterrupted run");

    let cut = tmp.path().join("cut");
    let stopped = ppo::run_until(&args(&ctrl, &cut, &[]), Some(CHECKPOINT_EVERY)).expect("run");
    assert!(stopped.is_none(), "stopped early");
    assert!(
        !cut.join("encoder.onnx").exists(),
        "an interrupted run exports nothing"
    );
    // A resume with other settings, or where there is no checkpoint, says why.
    let err = ppo::run(&args(&ctrl, &cut, &["--resume", "--ent-coef", "0.1"]))
        .expect_err("other settings");
    assert!(format!("{err:#}").contains("other settings"), "{err:#}");
    let err =
        ppo::run(&args(&ctrl, &tmp.path().join("none"), &["--resume"])).expect_err("no checkpoint");
    assert!(format!("{err:#}").contains("no checkpoint"), "{err:#}");

    let again = tmp.path().join("again");
    copy_dir(&cut, &again);
    ppo::run(&args(&ctrl, &cut, &["--resume"])).expect("resume");
    let (w, c) = (metrics(&whole), metrics(&cut));
    assert_eq!(c.len(), 2 * CHECKPOINT_EVERY, "each iteration logged once");
    for (i, (a, b)) in w.iter().zip(&c).enumerate() {
        assert_eq!(b["iteration"], i, "in order");
        // The same schedule on both sides of the cut; the same numbers before it.
        assert_eq!(
            a["charts/learning_rate"], b["charts/learning_rate"],
            "iteration {i}"
        );
        if i < CHECKPOINT_EVERY {
            assert_eq!(a, b, "iteration {i}");
        }
    }
    assert!(cut.join("encoder.onnx").exists() && cut.join("decoder.onnx").exists());
    // Resuming the same checkpoint twice gives the same model.
    ppo::run(&args(&ctrl, &again, &["--resume"])).expect("resume again");
    let read = |d: &std::path::Path| std::fs::read(d.join("encoder.onnx")).expect("encoder");
    assert_eq!(read(&cut), read(&again));
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("dir") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
    }
}
