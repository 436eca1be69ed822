//! The README's training example on the bundled demonstration bag, as the README writes it:
//! `phantom train …` runs `phantom-train …` (tools/src/train_cmd.rs), so the line runs here
//! through the built `phantom-train`, from a scratch folder that sees the checkout's `bags/`.
use std::path::PathBuf;
use std::process::Command;

const STAGE1: &str = "phantom train stage1 --bags bags/nmpc_demo.mcap --out stage1_demo --epochs 1";

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn stage1_trains_on_the_nmpc_demonstration() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let block = readme
        .split("\n## Example bags (`bags/`)\n")
        .nth(1)
        .and_then(|s| s.split("```sh\n").nth(1))
        .and_then(|b| b.split("\n```").next())
        .expect("the README's \"Example bags (`bags/`)\" section has a ```sh block");
    assert!(
        block.lines().any(|l| l == STAGE1),
        "the README's example block lacks the line `{STAGE1}`"
    );
    let dir = tempfile::tempdir().expect("tmp");
    std::os::unix::fs::symlink(repo().join("bags"), dir.path().join("bags")).expect("symlink");
    let args: Vec<&str> = STAGE1.split_whitespace().skip(2).collect();
    let out = Command::new(env!("CARGO_BIN_EXE_phantom-train"))
        .current_dir(dir.path())
        .args(&args)
        .output()
        .expect("run phantom-train");
    assert!(
        out.status.success(),
        "`{STAGE1}` failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let out_dir = dir.path().join("stage1_demo");
    for f in ["decoder.onnx", "controller.json", "stage1_report.json"] {
        assert!(out_dir.join(f).exists(), "{f} missing");
    }
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("stage1_report.json")).expect("report"))
            .expect("json");
    assert!(r["samples"].as_u64().unwrap_or(0) > 100, "{r}");
    assert_eq!(r["episodes"], 1, "{r}");
}
