//! The installed nodes in closed loop with the independent MuJoCo field
//! (`tests/python/mujoco_field.py`: the sysid tests' skid-steer with wheel-ground contact, crop
//! rows of stems with leaf clutter, a 20,000-ray Livox-layout cloud, IMU and odometry, in real
//! time over rclpy / Fast DDS). The node knows that world only through its topics; the outcome
//! is measured in the simulator (its ground truth), not taken from the node. Own
//! `ROS_DOMAIN_ID` per run.
mod common;

use std::path::Path;
use std::process::Command;

use common::{install, python, repo, TestDir};
use serde_json::Value;

/// Installs the package into a scratch prefix and runs mujoco_field.py with `args` around its
/// `node` (given `node_args`, its ROS arguments), on a domain of its own (the field refuses a
/// domain where someone else already publishes; then the next one is tried). Asserts that the
/// run itself went through (the node came up, published, and exited cleanly on SIGINT) and
/// returns the outcome.
fn field(test: &str, node: &str, args: &[&str], node_args: &[&str], offset: u32) -> Value {
    let dir = TestDir::new(test);
    let prefix = dir.path().join("install");
    install(&prefix);
    let exe = prefix.join("lib/phantom").join(node);
    let r = field_run(dir.path(), Some((&exe, node_args)), args, offset);
    assert!(
        r["error"].is_null(),
        "{}; node log:\n{}",
        r["error"],
        log(&r)
    );
    assert_eq!(r["exit_code"], 0, "exit code; node log:\n{}", log(&r));
    assert_eq!(r["cmds_nonfinite"], 0);
    r
}

/// One mujoco_field.py run with `args` (around the executable `node` and its ROS arguments,
/// if any).
fn field_run(dir: &Path, node: Option<(&Path, &[&str])>, args: &[&str], offset: u32) -> Value {
    let out = dir.join("field.json");
    for attempt in 0..3 {
        let domain = 100 + (std::process::id() + offset + 37 * attempt) % 100;
        let mut cmd = Command::new(python());
        cmd.arg(repo().join("tests/python/mujoco_field.py"))
            .args(args)
            .arg("--json")
            .arg(&out)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp");
        if let Some((exe, node_args)) = node {
            // PREFIX/lib/phantom/NODE, found as `ros2 run` finds it.
            let prefix = exe.ancestors().nth(3).expect("an installed node");
            cmd.arg("--node")
                .arg(exe)
                .env("AMENT_PREFIX_PATH", prefix)
                .arg("--")
                .args(node_args);
        }
        let status = cmd.status().expect("run mujoco_field.py");
        let r: Value = serde_json::from_slice(&std::fs::read(&out).unwrap_or_else(|e| {
            panic!("mujoco_field.py ({status}) wrote no {}: {e}", out.display())
        }))
        .expect("json");
        let busy = r["error"]
            .as_str()
            .is_some_and(|e| e.starts_with("domain busy"));
        if !busy {
            return r;
        }
        eprintln!("domain {domain}: {}; trying another", r["error"]);
    }
    panic!("no free ROS_DOMAIN_ID in three tries");
}

/// The run's node log, for failure messages.
fn log(r: &Value) -> &str {
    r["node_log_tail"].as_str().unwrap_or_default()
}

#[test]
fn under_canopy_drives_down_a_mujoco_row_between_the_stems() {
    // A 4 m row on grass (four rows of stems, gaps, leaves), the node bare.
    let r = field(
        "mujoco-row",
        "under_canopy",
        &["--terrain", "grass", "--rows", "4", "--seed", "3"],
        &[],
        0,
    );
    assert!(
        r["error"].is_null(),
        "{}; node log:\n{}",
        r["error"],
        log(&r)
    );
    let nonzero = r["cmds_nonzero"].as_u64().unwrap_or(0);
    assert!(
        nonzero >= 10,
        "{nonzero} non-zero commands; node log:\n{}",
        log(&r)
    );
    // From 0.6 m before the rows: at least 3 m along them, and the scans reached the node.
    let progress = r["progress_m"].as_f64().unwrap_or(0.0);
    assert!(
        progress >= 3.0,
        "advanced {progress} m ({}); node log:\n{}",
        r["row_outcome"],
        log(&r)
    );
    assert!(
        r["lidar"]["returns_mean"].as_u64().unwrap_or(0) > 500,
        "{}",
        r["lidar"]
    );
    let hits = r["stems_hit"].as_u64().expect("stems_hit");
    assert!(hits <= 2, "{hits} stems hit on a 4 m row");
}

#[test]
fn nmpc_expert_reaches_waypoints_on_mujoco_grass() {
    // Three waypoints with gentle turns, 0.3 m tolerance, as the Path on /phantom/waypoints.
    let r = field(
        "mujoco-waypoints",
        "nmpc_expert",
        &[
            "--terrain",
            "grass",
            "--route",
            "[[1.5, 0.0], [3.0, 0.6], [4.2, 1.6]]",
            "--tolerance",
            "0.3",
        ],
        &[],
        50,
    );
    assert!(
        r["error"].is_null(),
        "{}; node log:\n{}",
        r["error"],
        log(&r)
    );
    assert_eq!(
        r["waypoints_reached"],
        3,
        "reached at {} s, closest approaches {} m; node log:\n{}",
        r["reached_at_s"],
        r["closest_m"],
        log(&r)
    );
    assert_eq!(r["exit_code"], 0, "exit code; node log:\n{}", log(&r));
}

/// Planners and waypoint managers republish an unchanged route, often at 1–10 Hz. Each
/// republication used to restart `nmpc_expert`'s solver (with a calibrated model a 1 s limit
/// cycle, v to 0 every second: 1 of 8 waypoints where the route sent once reached 8) and send
/// the `waypoint` node back to the route's first point. Both nodes, bare, on the route of
/// `nmpc_expert_reaches_waypoints_on_mujoco_grass`, republished at 10 Hz (the NMPC) and 1 and
/// 10 Hz (the waypoint policy): the waypoints reached are those of the route sent once.
#[test]
fn a_route_republished_unchanged_reaches_what_the_route_sent_once_reaches() {
    let route = [
        "--terrain",
        "grass",
        "--route",
        "[[1.5, 0.0], [3.0, 0.6], [4.2, 1.6]]",
        "--tolerance",
        "0.3",
    ];
    let run = |node: &str, hz: &str, offset: u32| {
        let mut args = route.to_vec();
        args.extend(["--republish-hz", hz]);
        let r = field(
            &format!("mujoco-republish-{node}-{hz}"),
            node,
            &args,
            &[],
            offset,
        );
        if hz != "0" {
            assert!(
                r["republished"].as_u64().unwrap_or(0) >= 3,
                "the route was republished: {}",
                r["republished"]
            );
        }
        r["waypoints_reached"].as_u64().expect("waypoints_reached")
    };
    let nmpc = run("nmpc_expert", "10", 80);
    assert_eq!(nmpc, 3, "nmpc_expert with the route republished at 10 Hz");
    let once = run("waypoint", "0", 83);
    assert!(
        once >= 2,
        "the waypoint policy with the route sent once: {once} of 3"
    );
    for (hz, offset) in [("1", 86), ("10", 89)] {
        let again = run("waypoint", hz, offset);
        assert!(
            again >= once,
            "waypoint, route republished at {hz} Hz: {again} of 3, sent once {once}"
        );
    }
}

/// The field's own check of what the tests above assert on: a robot held on a turn into the
/// row it starts beside hits stems, and they are counted (once per contact episode).
#[test]
fn the_field_counts_stems_a_robot_is_driven_into() {
    let dir = TestDir::new("mujoco-stems");
    let r = field_run(
        dir.path(),
        None,
        &["--rows", "2", "--drive", "0.4", "0.6", "--duration", "5"],
        70,
    );
    assert!(r["error"].is_null(), "{}", r["error"]);
    let hits = r["stems_hit"].as_u64().expect("stems_hit");
    assert!(
        (1..=10).contains(&hits),
        "{hits} stems hit turning into the row"
    );
    assert_eq!(r["end_reached"], false);
}

/// The `field` node in a MuJoCo field of two 4 m corridors (grass; crop rows without leaves,
/// whose tips hanging within a few centimetres of the body the node's proximity detector takes
/// for stems: `transfer_bench.py --scenario field` measures that): the node bare, as
/// `ros2 run phantom field -p field.rows:=2`. Its own account on `/phantom/status` must match
/// the simulator's: the first row driven end to end, its end found, the row change started;
/// then either both rows driven end to end and `done`, or the row change's failure reported
/// as an intervention with its reason, the robot never far into a row it was not sent to.
/// (Measured: the robot turns at 0.37 of the commanded yaw rate here, the row-change model
/// was trained on a twin that turns at about 0.7, so the half circle comes out about twice as
/// wide: the robot strays from the route or reaches the row beyond the next, and the node
/// reports which.)
#[test]
fn field_node_drives_a_mujoco_row_and_its_row_change_is_reported_as_it_went() {
    const ROW_M: f64 = 4.0;
    let r = field(
        "mujoco-field",
        "field",
        &[
            "--terrain",
            "grass",
            "--rows",
            "4",
            "--corridors",
            "2",
            "--no-leaves",
            "--seed",
            "5",
            "--duration",
            "90",
        ],
        &[
            "-p",
            "field.rows:=2",
            "-p",
            "row_change.row_spacing_m:=0.76",
        ],
        20,
    );
    let f = &r["field"];
    let context = format!("field outcome {f}; node log:\n{}", log(&r));
    let mut phases: Vec<&str> = Vec::new();
    for p in f["phases"].as_array().expect("phases") {
        let name = p[1].as_str().unwrap_or_default();
        if phases.last() != Some(&name) {
            phases.push(name);
        }
    }
    let row = phases.iter().position(|p| *p == "row");
    let turn = phases.iter().position(|p| *p == "row_change");
    assert!(
        matches!((row, turn), (Some(a), Some(b)) if a < b),
        "phases {phases:?}: no row then row change; {context}"
    );
    let ends = f["corridors_end_to_end"].as_array().expect("ends");
    assert_eq!(ends.first(), Some(&Value::from(0)), "{context}");
    let truth_rows = f["rows_end_to_end"].as_u64().expect("rows_end_to_end");
    if f["node_done"] == true {
        assert_eq!(truth_rows, 2, "the node says done; {context}");
    } else {
        assert_eq!(f["outcome"], "intervention", "{context}");
        let reason = f["interventions"][0]["reason"].as_str().unwrap_or_default();
        assert!(
            !reason.is_empty(),
            "an intervention without a reason; {context}"
        );
        assert!(truth_rows < 2, "waiting after both rows; {context}");
    }
    // Into a row it was not sent to, at most a robot length and the back-off.
    for v in f["visits"].as_array().expect("visits") {
        let c = v["corridor"].as_i64().expect("corridor");
        if c != 0 && c != 1 {
            let x0 = v["x_min"].as_f64().unwrap_or(0.0).max(0.0);
            let x1 = v["x_max"].as_f64().unwrap_or(0.0).min(ROW_M);
            assert!(
                x1 - x0 <= 1.5,
                "{:.2} m down corridor {c}; {context}",
                x1 - x0
            );
        }
    }
}

/// Issue 27's closed-loop goal, on the slope recording's world: the ground tilted 5° falling
/// toward world +y (`--slope-deg 5 --downhill-deg 90`, as `tools/tests/sysid_mujoco.rs`'s
/// slope bag). The twin reaches the NMPC only through a bag and sysid: a 60 s open-loop bag of
/// this simulator on that slope (`mujoco_skid_steer.py 1 --field`), `phantom sysid --out`, and
/// `nmpc_expert -p model_from_twin:=true -p twin_params:=<it>`; never MuJoCo's own parameters.
/// On one seeded route of 6 waypoints the calibrated NMPC reaches at least as many as the
/// shipped one and keeps within 10 % of its cross-track RMS or better (the margin: two
/// real-time runs of one controller differ by a few percent).
///
/// The QP's wall-clock limit is raised to 1 s: a debug build on a loaded machine exceeds the
/// shipped 0.1 s and the node brakes, which measures the machine, not the model
/// (`qp_max_iterations` still bounds each solve). `transfer_bench.py --slope-deg 5
/// --scenario waypoints --terrain grass --runs 5` measures the full figure on release builds.
#[test]
fn calibrated_nmpc_tracks_a_mujoco_slope_at_least_as_well() {
    let dir = TestDir::new("mujoco-slope-nmpc");
    let prefix = dir.path().join("install");
    install(&prefix);
    let slope = ["--slope-deg", "5", "--downhill-deg", "90"];
    let bag = dir.path().join("slope.mcap");
    let gen = Command::new(python())
        .arg(repo().join("tests/python/mujoco_skid_steer.py"))
        .arg(&bag)
        .args(["1", "--field"])
        .args(slope)
        .output()
        .expect("run python");
    assert!(
        gen.status.success(),
        "{}",
        String::from_utf8_lossy(&gen.stderr)
    );
    let twin = dir.path().join("twin_slope.yaml");
    let sysid = Command::new(prefix.join("lib/phantom/phantom"))
        .arg("sysid")
        .arg(&bag)
        .args(["--bootstrap", "0", "--out"])
        .arg(&twin)
        .output()
        .expect("run phantom sysid");
    let said = String::from_utf8_lossy(&sysid.stderr);
    assert!(sysid.status.success(), "{said}");
    assert!(said.contains("found world_force"), "{said}");
    let mut world = vec![
        "--terrain",
        "grass",
        "--waypoints",
        "6",
        "--seed",
        "7",
        "--tolerance",
        "0.3",
    ];
    world.extend(slope);
    let exe = prefix.join("lib/phantom/nmpc_expert");
    let budget = ["-p", "configs.baseline.qp_time_limit_s:=1.0"];
    let twin_arg = format!("twin_params:={}", twin.display());
    let mut calibrated = budget.to_vec();
    calibrated.extend(["-p", "model_from_twin:=true", "-p", &twin_arg]);
    let run = |node_args: &[&str], offset: u32| {
        let r = field_run(dir.path(), Some((&exe, node_args)), &world, offset);
        assert!(
            r["error"].is_null(),
            "{}; node log:\n{}",
            r["error"],
            log(&r)
        );
        (
            r["waypoints_reached"].as_u64().expect("waypoints_reached"),
            r["track_err_rms_m"].as_f64().expect("track_err_rms_m"),
        )
    };
    let (reached_0, err_0) = run(&budget, 110);
    let (reached_1, err_1) = run(&calibrated, 113);
    eprintln!(
        "slope 5°: shipped NMPC {reached_0}/6 reached, cross-track RMS {err_0:.3} m; \
         calibrated {reached_1}/6, {err_1:.3} m"
    );
    assert!(reached_1 >= reached_0, "{reached_1} < {reached_0}");
    assert!(err_1 <= 1.1 * err_0, "{err_1} m vs {err_0} m");
}
