//! Shared by the nodes' integration tests: where the repo and its Python venv are, and scratch
//! folders that do not outlive the test.
#![allow(dead_code)]
use std::path::{Path, PathBuf};

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The venv's Python (or `PHANTOM_PYTHON`), which tests/setup_python.sh creates.
pub fn python() -> PathBuf {
    let path = std::env::var_os("PHANTOM_PYTHON")
        .map_or_else(|| repo().join(".venv/bin/python"), PathBuf::from);
    assert!(
        path.exists(),
        "{} missing: run tests/setup_python.sh (or tests/run.sh)",
        path.display()
    );
    path
}

/// Lays out the ament prefix at `prefix` with deploy/install.sh from this build's binaries
/// (hard-linked, as `--from-target` does), the way `ros2 run phantom ...` finds them.
pub fn install(prefix: &Path) {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_phantom"));
    let status = std::process::Command::new("bash")
        .arg(repo().join("deploy/install.sh"))
        .arg("--from-target")
        .arg(exe.parent().expect("target dir"))
        .arg(prefix)
        .status()
        .expect("run install.sh");
    assert!(status.success(), "deploy/install.sh failed");
}

/// In a `phantom doctor` table: the status column of the row whose check is `check`, and its
/// detail.
pub fn status_of<'a>(table: &'a str, check: &str) -> (&'a str, &'a str) {
    for line in table.lines() {
        if let Some(rest) = line.strip_prefix(check) {
            if rest.starts_with("  ") {
                let rest = rest.trim_start();
                let (status, detail) = rest.split_once(' ').unwrap_or((rest, ""));
                return (status, detail.trim());
            }
        }
    }
    panic!("no row `{check}` in\n{table}");
}

/// `$TMPDIR/phantom-NAME-PID`, emptied on creation and removed when dropped. It must go: an
/// installed test prefix hard-links the build's binaries, so a leftover one keeps every
/// replaced binary's blocks on disk (gigabytes per run). A failing test keeps it for
/// inspection and says where it is; `PHANTOM_KEEP_TEST_DIRS=1` keeps it always.
pub struct TestDir(PathBuf);

impl TestDir {
    /// Creates the folder for test `name`.
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("phantom-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("PHANTOM_KEEP_TEST_DIRS").is_some() {
            eprintln!(
                "kept {} (remove it when done: it may hard-link build outputs)",
                self.0.display()
            );
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
