//! `params/nmpc_expert.yaml` parses, is valid, has the six expert configurations, and each
//! builds an NMPC that solves a first step.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::collections::BTreeMap;

use phantom_core::expert::{NmpcExpert, NmpcExpertParams, NmpcSettings, RobotState};
use serde::Deserialize;

#[derive(Deserialize)]
struct Node {
    #[serde(rename = "ros__parameters")]
    params: NmpcExpertParams,
}

#[test]
fn params_file_has_six_valid_configs() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../params/nmpc_expert.yaml");
    let text = std::fs::read_to_string(path).expect("params file");
    let file: BTreeMap<String, Node> = serde_norway::from_str(&text).expect("parses");
    let p = &file["nmpc_expert"].params;
    p.validate().expect("valid");
    assert_eq!(p.config, "baseline");
    assert_eq!(p.configs.len(), 6, "{:?}", p.configs.keys());
    assert_eq!(p.selected(), Some(&NmpcSettings::default()));
    assert_eq!(p.configs["fast"].v_ref_m_s, 0.9);
    assert_eq!(p.configs["fast"].horizon, 20);
    for (name, s) in &p.configs {
        let mut e = NmpcExpert::new(s).expect(name);
        e.set_waypoints(&[[0.0, 0.0], [3.0, 0.5]]).expect("path");
        let o = e.step(&RobotState::default(), 0);
        assert!(!o.status.is_braking(), "{name}: {}", o.status);
        assert!(o.v_m_s > 0.0, "{name}: starts moving");
    }
}

#[test]
fn unknown_field_is_refused() {
    let text = "nmpc_expert:\n  ros__parameters:\n    configs:\n      a: {horizn: 3}\n";
    let r: Result<BTreeMap<String, Node>, _> = serde_norway::from_str(text);
    assert!(r.is_err());
}
