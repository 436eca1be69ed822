//! Bags checked against independent implementations: the Python `mcap` + `mcap-ros2-support`
//! readers and `rosbags` read what we write; rclpy-serialized messages written by the Python
//! `mcap` writer with rosbag2's schema text read back in Phantom with equal values.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use phantom_bag::{BagReader, Filter, WriterSettings};
use phantom_msgs::{any, definition, interfaces, samples};
use serde_json::{json, Value};

#[test]
fn python_readers_decode_every_sample_we_write() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("samples.mcap");
    // Small chunks so the bag has many of them and log-time merging across chunks is exercised.
    let settings = WriterSettings {
        chunk_size_bytes: 4096,
        ..WriterSettings::default()
    };
    let expected = common::write_samples(&bag, settings);
    let types: std::collections::BTreeSet<_> = expected
        .iter()
        .map(|e| e["type"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(
        types.len(),
        any::supported_type_names().len(),
        "every supported type"
    );
    let exp_path = dir.path().join("expected.jsonl");
    let lines: Vec<String> = expected.iter().map(Value::to_string).collect();
    std::fs::write(&exp_path, lines.join("\n")).unwrap();
    let report = dir.path().join("report.json");
    common::run_python("bag_read_check.py", &[&bag, &exp_path, &report]);
    let report: Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let failures = report["failures"].as_array().unwrap();
    assert!(
        failures.is_empty(),
        "Python readers disagree:\n{failures:#?}"
    );
    assert_eq!(report["counts"]["mcap_ros2"], json!(expected.len()));
    assert_eq!(report["counts"]["rosbags"], json!(expected.len()));
}

#[test]
fn rclpy_bag_from_python_mcap_writer_reads_with_equal_values() {
    let dir = tempfile::tempdir().unwrap();
    // rclpy has no Livox package; those types are covered by the rosbags/mcap_ros2 direction.
    let samples: Vec<_> = samples::all()
        .unwrap()
        .into_iter()
        .filter(|s| !s.type_name.starts_with("livox_ros_driver2/"))
        .collect();
    let items: Vec<Value> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            json!({
                "topic": common::topic_of(s.type_name),
                "type": s.type_name,
                "definition": definition::concatenated(s.type_name).unwrap(),
                "type_hash": interfaces::lookup(s.type_name).unwrap().type_hash,
                "log_time": 1_000_000_000u64 + i as u64 * 1000,
                "msg": s.json,
            })
        })
        .collect();
    let input = dir.path().join("in.json");
    std::fs::write(&input, serde_json::to_vec(&items).unwrap()).unwrap();
    let bag = dir.path().join("rclpy.mcap");
    let payloads = dir.path().join("payloads.json");
    common::run_python("bag_write_rclpy.py", &[&input, &bag, &payloads]);
    let payloads: Vec<String> = serde_json::from_slice(&std::fs::read(&payloads).unwrap()).unwrap();

    let reader = BagReader::open(&bag).unwrap();
    let got: Vec<_> = reader
        .messages(Filter::all())
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(got.len(), samples.len());
    for ((m, s), hex) in got.iter().zip(&samples).zip(&payloads) {
        assert_eq!(m.type_name(), s.type_name);
        assert_eq!(m.topic(), common::topic_of(s.type_name));
        assert_eq!(m.publish_time + 1000, m.log_time);
        let data_hex: String = m.data().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(&data_hex, hex, "{}: bag bytes are rclpy's", s.type_name);
        assert_eq!(
            m.to_json().unwrap(),
            Some(s.json.clone()),
            "{}: decoded value equals what rclpy serialized",
            s.type_name
        );
        assert_eq!(
            m.channel.schema_data.as_ref(),
            definition::concatenated(s.type_name).unwrap().as_bytes()
        );
    }
}
