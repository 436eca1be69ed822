//! Every node started bare from an installed prefix, the way `ros2 run phantom <node>` starts
//! it: no arguments, no params file. Each must find the package's params and its bundled
//! models through the prefix and do its job against an rclpy peer on Fast DDS (own
//! `ROS_DOMAIN_ID` per test).
mod common;

use std::path::Path;
use std::process::Command;

use common::{install, python, repo, TestDir};
use serde_json::Value;

fn domain(offset: u32) -> u32 {
    100 + (std::process::id() + offset) % 100
}

fn commands_in<'a>(r: &'a Value, phase: &'a str) -> Vec<&'a Value> {
    r["cmds"]
        .as_array()
        .expect("cmds")
        .iter()
        .filter(|c| c[3] == phase)
        .collect()
}

/// The grid-policy node `node` drives from the peer's cloud, IMU and odometry with its bundled
/// model, stops when they go silent and exits cleanly on SIGINT.
fn grid_node_runs_bare(node: &str, offset: u32) {
    let dir_guard = TestDir::new(&format!("bare-{node}"));
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let r = common::run_grid_node_peer(&dir, node, 4, Path::new(""), domain(offset), &prefix);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    let model = format!(
        "share/phantom/models/{}",
        if node == "row_change" {
            "row_change_vq"
        } else {
            "phantom"
        }
    );
    assert!(
        stderr.contains(&model),
        "{node} did not load its bundled model:\n{stderr}"
    );
    let live = commands_in(&r, "live");
    let window = r["live_window"].as_array().expect("window");
    let live_s = window[1].as_f64().unwrap_or(0.0) - window[0].as_f64().unwrap_or(0.0);
    assert!(
        live.len() as f64 >= 0.9 * live_s * 10.0,
        "{} commands in {live_s:.1} s at the model's 10 Hz; stderr:\n{stderr}",
        live.len()
    );
    assert!(
        live.iter().any(|c| c[1] != 0.0 || c[2] != 0.0),
        "{node} never moved on the peer's inputs; stderr:\n{stderr}"
    );
    common::assert_zero_after(&commands_in(&r, "stale"), 0.3, "the cloud was stale");
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
}

#[test]
fn under_canopy_runs_bare_with_its_bundled_model() {
    grid_node_runs_bare("under_canopy", 0);
}

#[test]
fn row_change_runs_bare_with_its_bundled_model() {
    grid_node_runs_bare("row_change", 1);
}

#[test]
fn field_runs_bare_with_its_bundled_models_and_says_it_is_stuck_on_static_odometry() {
    // The peer's rows run through the whole grid (no row end) and its odometry never moves:
    // a robot commanded forward that does not move is stuck, and the node must say so (log
    // and /phantom/status) and start its recovery, not drive on blind.
    let dir_guard = TestDir::new("bare-field");
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let r = common::run_grid_node_peer(&dir, "field", 6, Path::new(""), domain(9), &prefix);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    for model in [
        "share/phantom/models/phantom",
        "share/phantom/models/row_change_vq",
    ] {
        assert!(
            stderr.contains(model),
            "field did not load {model}:\n{stderr}"
        );
    }
    let live = commands_in(&r, "live");
    assert!(
        live.iter().any(|c| c[1].as_f64().unwrap_or(0.0) > 0.1),
        "field never drove on the peer's rows; stderr:\n{stderr}"
    );
    let fields: Vec<Value> = r["statuses"]
        .as_array()
        .expect("statuses")
        .iter()
        .filter_map(|s| s[2].as_str())
        .filter_map(|t| serde_json::from_str::<Value>(t).ok())
        .map(|s| s["field"].clone())
        .collect();
    assert!(
        fields.iter().any(|f| f["phase"] == "row" && f["row"] == 0),
        "no field status in row 0; stderr:\n{stderr}"
    );
    let stuck = fields.iter().find(|f| {
        f["phase"] == "recovery" && f["reason"].as_str().is_some_and(|t| t.starts_with("stuck"))
    });
    assert!(
        stuck.is_some(),
        "no recovery from being stuck on /phantom/status; stderr:\n{stderr}"
    );
    assert!(
        stderr.contains("stuck: motion commanded, none measured"),
        "the log does not say it is stuck:\n{stderr}"
    );
    common::assert_zero_after(&commands_in(&r, "stale"), 0.3, "the cloud was stale");
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
}

/// `waypoint` bare, and `nmpc_expert -p config:=tight_tolerance` (a configuration only the
/// package's params file defines), each follow the peer's Path (2, 0) → (2, 2) → (0, 2) around
/// a unicycle robot in rclpy and pass within 0.35 m of `target`.
fn follows_a_path_bare(node: &str, extra: &str, offset: u32, target: (f64, f64)) -> Value {
    let r = waypoint_peer(node, extra, offset, &[]);
    let stderr = r["stderr"].as_str().unwrap_or_default().to_owned();
    let traj = r["traj"].as_array().expect("traj");
    assert!(
        traj.iter().any(|t| t[4].as_f64().unwrap_or(0.0) != 0.0),
        "{node} never commanded motion; stderr:\n{stderr}"
    );
    let closest = traj
        .iter()
        .map(|t| {
            (t[1].as_f64().unwrap_or(0.0) - target.0).hypot(t[2].as_f64().unwrap_or(0.0) - target.1)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest < 0.35,
        "{node}: closest approach to {target:?} {closest:.2} m; stderr:\n{stderr}"
    );
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
    r
}

/// Runs the unicycle peer of `tests/python/waypoint_peer.py` around `node`, started from an
/// installed prefix with `extra` ROS arguments.
fn waypoint_peer(node: &str, extra: &str, offset: u32, env: &[(&str, &str)]) -> Value {
    let dir_guard = TestDir::new(&format!("bare-{node}-{offset}"));
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let out = dir.join("peer.json");
    let status = Command::new(python())
        .arg(repo().join("tests/python/waypoint_peer.py"))
        .arg(&out)
        .arg(prefix.join("lib/phantom").join(node))
        .arg("")
        .envs(env.iter().copied())
        .env("PHANTOM_NODE_ARGS", extra)
        .env("ROS_DOMAIN_ID", domain(offset).to_string())
        .env("AMENT_PREFIX_PATH", &prefix)
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .status()
        .expect("peer");
    assert!(status.success(), "the peer failed");
    serde_json::from_slice(&std::fs::read(&out).expect("out")).expect("json")
}

/// Solves that succeeded and the largest failure count on /phantom/status.
fn solver_counts(r: &Value) -> (usize, u64) {
    let statuses = r["statuses"].as_array().expect("statuses");
    let failures = statuses
        .iter()
        .filter_map(|s| s["solve_failures"].as_u64())
        .max()
        .unwrap_or(0);
    let solved = statuses
        .iter()
        .filter(|s| {
            s["solver"]
                .as_str()
                .is_some_and(|t| t.starts_with("solved"))
        })
        .count();
    (solved, failures)
}

#[test]
fn an_nmpc_whose_solves_fail_says_so_in_its_log_and_status() {
    // A QP time limit no solve can meet (1 ns) makes every solve fail. Whatever the cause (in
    // issue 18 a prediction that diverged), a failed solve brakes, and it must be logged with
    // its reason and counted on /phantom/status, not leave the robot stopped in silence.
    let r = waypoint_peer(
        "nmpc_expert",
        "-p configs.baseline.qp_time_limit_s:=0.000000001",
        7,
        &[("PHANTOM_PEER_SECONDS", "8")],
    );
    let stderr = r["stderr"].as_str().unwrap_or_default();
    let (solved, failures) = solver_counts(&r);
    assert!(
        failures > 0,
        "no failure counted ({solved} solved):\n{stderr}"
    );
    assert!(
        stderr.contains("braking: QP time limit"),
        "{failures} failed solves and no reason in the log:\n{stderr}"
    );
    eprintln!("nmpc with a 1 ns QP time limit: {solved} solved, {failures} failed");
}

#[test]
fn an_nmpc_calibrated_with_the_sysid_lag_of_issue_18_solves() {
    // What `phantom sysid` returned on a MuJoCo skid-steer (τ_ω = 0.0115 s, far shorter than
    // the prediction step): with the RK4 prediction every solve failed (0 of 38) and the node
    // braked to zero; the exact lag solves it.
    let dir_guard = TestDir::new("bare-nmpc-twin");
    let twin = dir_guard.path().join("twin.yaml");
    std::fs::write(
        &twin,
        "twin:\n  ros__parameters:\n    first_order_lag:\n      tau_v_s: 0.023\n      tau_omega_s: 0.0115\n    omega_gain:\n      gain: 0.447\n",
    )
    .expect("twin file");
    let extra = format!(
        "-p model_from_twin:=true -p twin_params:={}",
        twin.display()
    );
    let r = waypoint_peer("nmpc_expert", &extra, 8, &[("PHANTOM_PEER_SECONDS", "8")]);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    let (solved, failures) = solver_counts(&r);
    eprintln!("nmpc with tau_omega 0.0115 s: {solved} solved, {failures} failed");
    // A solve may still miss its 0.1 s wall-clock limit on a loaded machine (a debug build
    // on shared cores); the model itself must not make them fail.
    assert!(
        solved > 0 && (failures as usize) < solved,
        "{solved} solved, {failures} failed:\n{stderr}"
    );
    let moving = r["statuses"]
        .as_array()
        .expect("statuses")
        .iter()
        .filter_map(|s| s["cmd"][0].as_f64())
        .any(|v| v > 0.05);
    assert!(moving, "never commanded motion:\n{stderr}");
}

#[test]
fn waypoint_runs_bare_and_follows_a_path() {
    follows_a_path_bare("waypoint", "", 2, (2.0, 0.0));
}

#[test]
fn nmpc_expert_runs_a_packaged_configuration_by_name() {
    // The NMPC tracks the path as a reference trajectory with a 3 s preview, so it rounds the
    // corners; its end is the last waypoint.
    let r = follows_a_path_bare("nmpc_expert", "-p config:=tight_tolerance", 3, (0.0, 2.0));
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(stderr.contains("config tight_tolerance"), "{stderr}");
    // It reports its solver on /phantom/status.
    assert!(
        r["statuses"]
            .as_array()
            .expect("statuses")
            .iter()
            .any(|s| s["solver"]
                .as_str()
                .is_some_and(|t| t.starts_with("solved"))),
        "no solved status reported"
    );
}

fn bare_peer(mode: &str, offset: u32) -> Value {
    let dir_guard = TestDir::new(&format!("bare-peer-{mode}"));
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);
    let work = dir.join("work");
    std::fs::create_dir_all(&work).expect("workdir");
    let out = dir.join("peer.json");
    let status = Command::new(python())
        .arg(repo().join("tests/python/bare_nodes_peer.py"))
        .arg(&out)
        .arg(mode)
        .arg(&work)
        .env("ROS_DOMAIN_ID", domain(offset).to_string())
        .env("AMENT_PREFIX_PATH", &prefix)
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .status()
        .expect("peer");
    assert!(status.success(), "the {mode} peer failed");
    serde_json::from_slice(&std::fs::read(&out).expect("out")).expect("json")
}

#[test]
fn record_runs_bare_and_writes_a_bag_the_python_readers_open() {
    let r = bare_peer("record", 4);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
    assert!(
        !r["files"].as_array().expect("files").is_empty(),
        "no bag written; stderr:\n{stderr}"
    );
    for reader in ["mcap", "rosbags"] {
        for topic in ["/bno055/imu", "/dlio/odom_node/odom", "/cmd_vel"] {
            let got = r[reader][topic].as_u64().unwrap_or(0);
            let sent = r["sent"][topic].as_u64().unwrap_or(0);
            // Best-effort sensor topics may lose a sample; the reliable command may not.
            let need = if topic == "/cmd_vel" {
                sent
            } else {
                sent * 9 / 10
            };
            assert!(
                got >= need,
                "{reader} read {got} of {sent} on {topic}; stderr:\n{stderr}"
            );
        }
    }
}

#[test]
fn twin_runs_bare_and_publishes_odometry() {
    let r = bare_peer("twin", 5);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    let odom = r["odom"].as_array().expect("odom");
    assert!(
        odom.len() > 50,
        "{} odometry messages; stderr:\n{stderr}",
        odom.len()
    );
    let x = odom.last().and_then(|p| p[0].as_f64()).unwrap_or(0.0);
    assert!(
        x > 0.3,
        "the twin moved {x:.2} m on 3 s at 0.4 m/s; stderr:\n{stderr}"
    );
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
}

#[test]
fn parameter_services_and_diagnostics_answer_rclpy() {
    let r = bare_peer("under_canopy", 6);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    // ListParameters: the node's real parameters, with the model's grid.
    let names: Vec<&str> = r["names"]
        .as_array()
        .expect("names")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for n in [
        "model_dir",
        "grid.resolution_m",
        "grid.height_bands_m",
        "safety.max_v_m_s",
        "safety.required_inputs",
        "use_sim_time",
    ] {
        assert!(names.contains(&n), "ListParameters lacks {n}: {names:?}");
    }
    // GetParameters: the values it runs with (the grid from the bundled model).
    let v = &r["values"];
    assert_eq!(v["grid.resolution_m"], 0.125, "{v}");
    assert_eq!(v["grid.cells_x"], 24, "{v}");
    assert_eq!(v["model_dir"], "phantom", "{v}");
    assert_eq!(v["safety.max_v_m_s"], 1.2, "{v}");
    assert_eq!(
        v["grid.height_bands_m"],
        serde_json::json!([0.1, 0.4, 0.4, 0.8, 0.8, 1.5])
    );
    assert_eq!(
        r["resolution_type"], 3,
        "DescribeParameters: PARAMETER_DOUBLE"
    );
    // SetParameters: a safety limit takes effect while driving; the grid is refused, saying why.
    assert_eq!(r["set_limit"]["successful"], true, "{}", r["set_limit"]);
    assert_eq!(r["set_cells"]["successful"], false);
    assert!(
        r["set_cells"]["reason"]
            .as_str()
            .is_some_and(|t| t.contains("read at start-up")),
        "{}",
        r["set_cells"]
    );
    assert_eq!(r["after"], serde_json::json!([0.3, 24]));
    let speeds = |k: &str| -> Vec<f64> {
        r[k].as_array()
            .expect("speeds")
            .iter()
            .filter_map(Value::as_f64)
            .collect()
    };
    let (before, after) = (speeds("v_before"), speeds("v_after"));
    assert!(
        before.iter().any(|v| v.abs() > 0.3 + 1e-9),
        "the bundled model never drove faster than 0.3 m/s before the change: {before:?}; stderr:\n{stderr}"
    );
    assert!(!after.is_empty(), "no commands after the change");
    assert!(
        after.iter().all(|v| v.abs() <= 0.3 + 1e-9),
        "commands above the new limit: {after:?}"
    );
    // /diagnostics: the node's status, with input ages and rates.
    let diags = r["diagnostics"].as_array().expect("diagnostics");
    let mine: Vec<&Value> = diags
        .iter()
        .flat_map(|a| a.as_array().into_iter().flatten())
        .filter(|s| s["name"] == "under_canopy")
        .collect();
    assert!(
        mine.len() >= 2,
        "{} statuses on /diagnostics; stderr:\n{stderr}",
        mine.len()
    );
    let last = mine.last().expect("a status");
    for key in [
        "cloud_age_s",
        "imu_age_s",
        "tick_rate_hz",
        "cloud_rate_hz",
        "compute_ms_max",
        "safety",
    ] {
        assert!(last["values"][key].is_string(), "no {key} in {last}");
    }
    let tick_hz: f64 = last["values"]["tick_rate_hz"]
        .as_str()
        .and_then(|t| t.parse().ok())
        .unwrap_or(0.0);
    assert!(
        (8.0..=12.0).contains(&tick_hz),
        "tick rate {tick_hz} Hz: {last}"
    );
    assert_eq!(r["exit_code"], 0, "exit code; stderr:\n{stderr}");
}
