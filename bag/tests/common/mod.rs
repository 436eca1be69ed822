//! Shared helpers for the bag tests: the Python venv, sample bags.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::Command;

use phantom_bag::{BagWriter, RawTopic, WriterSettings};
use phantom_msgs::{definition, interfaces, samples};
use serde_json::{json, Value};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The venv python (`PHANTOM_PYTHON` overrides); a clear failure when missing.
pub fn python() -> PathBuf {
    let path = std::env::var_os("PHANTOM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"));
    assert!(
        path.exists(),
        "{} is missing: run tests/setup_python.sh to create the Python venv (rclpy, mcap, mcap-ros2-support, rosbags)",
        path.display()
    );
    path
}

pub fn run_python(script: &str, args: &[&Path]) {
    let out = Command::new(python())
        .arg(repo().join("tests/python").join(script))
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// One topic per supported type, named after it.
pub fn topic_of(type_name: &str) -> String {
    format!("/samples/{}", type_name.replace('/', "_"))
}

/// Writes every sample of every supported type, interleaved across topics, log times 1 ms
/// apart (publish time 0.5 ms earlier), and returns the expected JSON lines.
pub fn write_samples(path: &Path, settings: WriterSettings) -> Vec<Value> {
    let mut w = BagWriter::create(path, settings).expect("create");
    let mut expected = Vec::new();
    for (i, s) in samples::all().expect("samples").into_iter().enumerate() {
        let topic = topic_of(s.type_name);
        let id = match w.topic_id(&topic) {
            Some(id) => id,
            None => {
                let hash = interfaces::lookup(s.type_name).expect("vendored").type_hash;
                let def = definition::concatenated(s.type_name).expect("definition");
                w.add_raw_topic(RawTopic::ros2(
                    &topic,
                    s.type_name,
                    &def,
                    &phantom_bag::qos::to_channel_yaml(&[phantom_bag::QosProfile::sensor_data()]),
                    hash,
                ))
                .expect("topic")
            }
        };
        let log_time = 1_700_000_000_000_000_000 + i as u64 * 1_000_000;
        w.write_raw(id, &s.cdr, log_time, log_time - 500_000)
            .expect("write");
        expected.push(json!({
            "topic": topic, "log_time": log_time, "publish_time": log_time - 500_000,
            "type": s.type_name, "msg": s.json,
        }));
    }
    w.finish().expect("finish");
    expected
}
