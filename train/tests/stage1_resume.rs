//! `phantom train stage1 --resume`: a run interrupted after a checkpoint continues from it to
//! the very bytes of the uninterrupted run (LPC, VQ-LPC, and in the twin), and a checkpoint of
//! another run, none, or a corrupt one is refused with the reason.
use std::path::Path;

use clap::Parser;
use phantom_train::dataset::Dataset;
use phantom_train::stage1::{self, Stage1Args, CHECKPOINT_EVERY, CHECKPOINT_FILE};

#[path = "common/weave.rs"]
mod weave;

fn demos() -> Dataset {
    let mut ds = Dataset::default();
    for (name, odom, cmds) in weave::episodes() {
        ds.push_episode(&name, odom, cmds);
    }
    ds
}

/// Two checkpoints' worth of epochs; the twin gets as many frames as BC sees samples.
fn args(out: &Path, mode: &[&str], extra: &[&str]) -> Stage1Args {
    let epochs = (2 * CHECKPOINT_EVERY).to_string();
    let mut argv = vec![
        "stage1",
        "--bags",
        "unused.mcap",
        "--out",
        out.to_str().unwrap_or_default(),
        "--hidden",
        "16",
        "--epochs",
        &epochs,
        "--batch-size",
        "32",
        "--codebook-size",
        "8",
        "--num-envs",
        "6",
        "--support-size",
        "200",
        "--seed",
        "7",
    ];
    argv.extend_from_slice(mode);
    argv.extend_from_slice(extra);
    Stage1Args::parse_from(argv)
}

fn run(a: &Stage1Args, ds: &Dataset, stop_after: Option<usize>) -> anyhow::Result<bool> {
    Ok(stage1::run_on_until(a, ds, std::time::Instant::now(), stop_after)?.is_some())
}

const OUTPUTS: [&str; 4] = [
    "decoder.onnx",
    "checkpoint.json",
    "controller.json",
    "metrics.jsonl",
];

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

/// Uninterrupted vs stopped after the first checkpoint and resumed: the same bytes.
fn resumes_to_the_same_bytes(mode: &[&str]) {
    let ds = demos();
    let tmp = tempfile::tempdir().expect("tempdir");
    let whole = tmp.path().join("whole");
    assert!(run(&args(&whole, mode, &[]), &ds, None).expect("uninterrupted run"));

    let cut = tmp.path().join("cut");
    let stopped = run(&args(&cut, mode, &[]), &ds, Some(CHECKPOINT_EVERY)).expect("cut run");
    assert!(!stopped, "the run went on past its stop");
    assert!(cut.join(CHECKPOINT_FILE).exists());
    assert!(
        !cut.join("decoder.onnx").exists(),
        "an interrupted run exports nothing"
    );
    let logged = String::from_utf8(read(&cut, "metrics.jsonl")).expect("utf-8");
    assert_eq!(
        logged.lines().count(),
        CHECKPOINT_EVERY,
        "epochs before the cut"
    );
    // An interrupted run may have logged past its checkpoint: such a line is dropped again.
    let last = logged.lines().last().unwrap_or_default();
    let past = last.replace(
        &format!("\"epoch\":{}", CHECKPOINT_EVERY - 1),
        &format!("\"epoch\":{CHECKPOINT_EVERY}"),
    );
    assert_ne!(past, last, "{last}");
    let more = format!("{logged}{past}\n");
    std::fs::write(cut.join("metrics.jsonl"), more).expect("write");

    assert!(run(&args(&cut, mode, &["--resume"]), &ds, None).expect("resume"));
    for name in OUTPUTS {
        assert!(
            read(&whole, name) == read(&cut, name),
            "{mode:?}: {name} differs after the resume"
        );
    }
}

#[test]
fn lpc_resumes_bit_identically() {
    resumes_to_the_same_bytes(&["--variant", "lpc"]);
}

#[test]
fn vq_lpc_resumes_bit_identically() {
    resumes_to_the_same_bytes(&["--variant", "vq-lpc"]);
}

#[test]
fn twin_mode_resumes_bit_identically() {
    // 216 training samples a twin epoch, as BC's: 20 epochs' frames.
    resumes_to_the_same_bytes(&["--mode", "twin", "--variant", "vq-lpc"]);
}

#[test]
fn another_runs_or_a_missing_or_corrupt_checkpoint_is_refused() {
    let ds = demos();
    let tmp = tempfile::tempdir().expect("tempdir");
    let cut = tmp.path().join("cut");
    run(&args(&cut, &[], &[]), &ds, Some(CHECKPOINT_EVERY)).expect("cut run");

    let err = run(&args(&cut, &[], &["--resume", "--beta", "0.01"]), &ds, None)
        .expect_err("other settings");
    let msg = format!("{err:#}");
    assert!(msg.contains("other settings"), "{msg}");
    assert!(
        msg.contains("beta: 0.002") && msg.contains("beta: 0.01"),
        "both settings printed: {msg}"
    );

    let none = tmp.path().join("none");
    let err = run(&args(&none, &[], &["--resume"]), &ds, None).expect_err("no checkpoint");
    let msg = format!("{err:#}");
    assert!(
        msg.contains("no checkpoint")
            && msg.contains(&*none.join(CHECKPOINT_FILE).to_string_lossy()),
        "{msg}"
    );

    std::fs::write(cut.join(CHECKPOINT_FILE), "{\"settings\": 3").expect("write");
    let err = run(&args(&cut, &[], &["--resume"]), &ds, None).expect_err("corrupt");
    let msg = format!("{err:#}");
    assert!(
        msg.contains("not a Stage I checkpoint") && msg.contains(CHECKPOINT_FILE),
        "{msg}"
    );
}
