//! Every supported type, byte for byte against rclpy's serializer (rosbags' for the Livox
//! types, which have no wheel), in both directions. The peer runs from the Python 3.12 venv
//! that `tests/setup_python.sh` creates (`PHANTOM_PYTHON` overrides its path).
use std::process::Command;

use phantom_msgs::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use phantom_msgs::{for_each_message_type, samples, RosMessage};
use serde_json::{json, Value};

#[path = "../../tests/support/venv.rs"]
mod venv;
use venv::{python, repo};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

/// Decodes `payload` as `type_name` with Phantom and encodes it again.
fn reencode(type_name: &str, payload: &[u8]) -> Vec<u8> {
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::TYPE_NAME {
                let msg = <$t>::from_cdr(payload).unwrap_or_else(|e| {
                    panic!("Phantom cannot decode the peer's {type_name}: {e}")
                });
                return msg.to_cdr().expect("encode");
            }
        };
    }
    for_each_message_type!(try_type);
    panic!("unsupported type {type_name}");
}

/// Runs `rclpy_cdr_check.py` on `samples`; its per-sample results.
fn check_with_rclpy(samples: &[samples::Sample], tag: &str) -> Vec<Value> {
    let input: Vec<Value> = samples
        .iter()
        .map(|s| json!({"type": s.type_name, "cdr_hex": hex(&s.cdr), "value": s.json}))
        .collect();
    let dir = std::env::temp_dir().join(format!("phantom-rclpy-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (inp, out) = (dir.join("in.json"), dir.join("out.json"));
    std::fs::write(&inp, serde_json::to_vec(&input).expect("json")).expect("write input");
    let status = Command::new(python())
        .arg(repo().join("tests/python/rclpy_cdr_check.py"))
        .args([&inp, &out])
        .status()
        .expect("run python");
    assert!(status.success(), "rclpy_cdr_check.py failed: {status}");
    let results: Vec<Value> =
        serde_json::from_slice(&std::fs::read(&out).expect("read output")).expect("output json");
    assert_eq!(results.len(), samples.len());
    results
}

/// Checks `samples` against rclpy; the types checked. Fails on any mismatch, either way:
/// rclpy's bytes must be ours, and the peer's bytes must decode in Phantom (`reencode`) to
/// the value we started from (compared as our own encoding, bit-exact for NaN too).
fn assert_matches_rclpy(
    samples: &[samples::Sample],
    tag: &str,
    reencode: fn(&str, &[u8]) -> Vec<u8>,
) -> std::collections::BTreeSet<&'static str> {
    let results = check_with_rclpy(samples, tag);
    let mut failures = Vec::new();
    let mut types = std::collections::BTreeSet::new();
    for (s, r) in samples.iter().zip(&results) {
        types.insert(s.type_name);
        for f in r["failures"].as_array().expect("failures") {
            failures.push(format!(
                "{}: {}",
                s.type_name,
                f.as_str().unwrap_or_default()
            ));
        }
        let theirs = unhex(r["peer_hex"].as_str().expect("peer_hex"));
        if reencode(s.type_name, &theirs) != s.cdr {
            failures.push(format!(
                "{}: peer bytes decode to another value",
                s.type_name
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
    types
}

#[test]
fn every_type_matches_rclpy_byte_for_byte_in_both_directions() {
    let samples = samples::all().expect("samples encode");
    let types = assert_matches_rclpy(&samples, "msg", reencode);
    let supported = phantom_msgs::any::supported_type_names();
    assert_eq!(
        types.len(),
        supported.len(),
        "every supported type is checked"
    );
}

/// Decodes `payload` as the lifecycle service half `type_name` and encodes it again.
fn reencode_service(type_name: &str, payload: &[u8]) -> Vec<u8> {
    fn again<T: ServiceHalf>(payload: &[u8]) -> Vec<u8> {
        T::from_cdr(payload)
            .unwrap_or_else(|e| panic!("Phantom cannot decode the peer's {}: {e}", T::TYPE_NAME))
            .to_cdr()
            .expect("encode")
    }
    match type_name.rsplit('/').next().unwrap_or_default() {
        "GetState_Request" | "GetAvailableStates_Request" | "GetAvailableTransitions_Request" => {
            again::<Empty>(payload)
        }
        "ChangeState_Request" => again::<ChangeStateRequest>(payload),
        "ChangeState_Response" => again::<ChangeStateResponse>(payload),
        "GetState_Response" => again::<GetStateResponse>(payload),
        "GetAvailableStates_Response" => again::<GetAvailableStatesResponse>(payload),
        "GetAvailableTransitions_Response" => again::<GetAvailableTransitionsResponse>(payload),
        other => panic!("unsupported service half {other}"),
    }
}

#[test]
fn lifecycle_services_match_rclpy_byte_for_byte_in_both_directions() {
    let samples = samples::lifecycle_services().expect("samples encode");
    let types = assert_matches_rclpy(&samples, "srv", reencode_service);
    // Both halves of the four services.
    assert_eq!(types.len(), 8, "{types:?}");
}
