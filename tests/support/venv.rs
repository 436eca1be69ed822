//! The repository and its Python venv, for the integration tests of every crate that talk to a
//! peer nobody here wrote (rclpy, onnxruntime, CasADi, MuJoCo). Included by path
//! (`#[path = "../../tests/support/venv.rs"] mod venv;`): the crates share no test crate.
#![allow(dead_code)]
use std::path::PathBuf;

/// The repository root, canonical: a venv's python finds its site-packages from its own path,
/// which must not go through `..` of a symlinked crate directory.
pub fn repo() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::canonicalize(&p).unwrap_or(p)
}

/// The venv's Python (or `PHANTOM_PYTHON`), which tests/setup_python.sh creates with every
/// peer the tests use.
pub fn python() -> PathBuf {
    let path = std::env::var_os("PHANTOM_PYTHON")
        .map_or_else(|| repo().join(".venv/bin/python"), PathBuf::from);
    assert!(
        path.exists(),
        "{} is missing: run tests/setup_python.sh (or tests/run.sh) to create the Python venv \
         (ROS 2 wheels, mcap, rosbags, onnxruntime, casadi, mujoco)",
        path.display()
    );
    path
}
