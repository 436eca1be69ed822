//! The NMPC predicting with the twin's own model (`model_from_twin`) against
//! its configuration's model, both driving the twin of `params/twin.yaml` (yaw-rate gain 0.7,
//! τ_ω 0.2 s, where the NMPC's default model assumes 1.0 and 0.15 s) along the same curved
//! paths. Measured: RMS distance to the path and the time to the goal.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod nmpc_common;
use std::collections::BTreeMap;

use phantom_core::expert::{NmpcExpert, NmpcExpertParams, RobotState};
use phantom_core::twin::{Twin, TwinInput, TwinParams, TwinState};
use serde::Deserialize;

#[derive(Deserialize)]
struct Node<T> {
    #[serde(rename = "ros__parameters")]
    params: T,
}

fn load<T: serde::de::DeserializeOwned>(file: &str, node: &str) -> T {
    let path = format!("{}/../params/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("params file");
    let mut nodes: BTreeMap<String, Node<T>> = serde_norway::from_str(&text).expect("parses");
    nodes.remove(node).expect("node").params
}

/// Drives the twin with the selected configuration; returns (RMS path distance m, seconds).
fn drive(params: &NmpcExpertParams, twin_params: &TwinParams, path: &[[f64; 2]]) -> (f64, f64) {
    let settings = params.selected().unwrap();
    let mut nmpc = NmpcExpert::new(settings).unwrap();
    nmpc.set_waypoints(path).unwrap();
    let mut twin = Twin::new(twin_params).unwrap();
    twin.set_state(TwinState::default());
    let (dt, substeps) = (settings.dt_s, 10);
    let (mut sq, mut n) = (0.0, 0usize);
    for k in 0..((60.0 / dt) as u64) {
        let s = *twin.state();
        let out = nmpc.step(&RobotState::from(&s), k * (dt * 1e9) as u64);
        if out.status.to_string().contains("goal reached") {
            return ((sq / n as f64).sqrt(), k as f64 * dt);
        }
        let cmd = TwinInput {
            v_m_s: out.v_m_s,
            omega_rad_s: out.omega_rad_s,
        };
        for _ in 0..substeps {
            let s = twin.step(cmd, dt / substeps as f64);
            sq += nmpc_common::distance(path, [s.x_m, s.y_m]).powi(2);
            n += 1;
        }
    }
    panic!("goal not reached in 60 s");
}

#[test]
fn predicting_with_the_twins_model_tracks_the_twin_at_least_as_well() {
    let twin: TwinParams = load("twin.yaml", "twin");
    let mut own: NmpcExpertParams = load("nmpc_expert.yaml", "nmpc_expert");
    assert!(!own.model_from_twin, "the shipped default");
    let mut from_twin = own.clone();
    from_twin.model_from_twin = true;
    from_twin.apply_twin(&twin);
    own.apply_twin(&twin); // a no-op: off
    let paths: [&[[f64; 2]]; 3] = [
        &[[0.0, 0.0], [2.0, 0.0], [4.0, 1.0], [6.0, 1.0]],
        &[[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]],
        &[[0.0, 0.0], [1.5, 0.8], [3.0, -0.8], [4.5, 0.8], [6.0, 0.0]],
    ];
    let (mut e_own, mut e_twin) = (0.0, 0.0);
    for path in paths {
        let (a, ta) = drive(&own, &twin, path);
        let (b, tb) = drive(&from_twin, &twin, path);
        println!(
            "path {path:?}: RMS distance own model {a:.4} m ({ta:.1} s), twin's model {b:.4} m ({tb:.1} s)"
        );
        e_own += a;
        e_twin += b;
    }
    println!(
        "mean RMS distance: own model {:.4} m, twin's model {:.4} m",
        e_own / 3.0,
        e_twin / 3.0
    );
    assert!(
        e_twin <= e_own * 1.02,
        "twin's model {e_twin} vs own {e_own}"
    );
}
