//! `row_change` against a real ROS 2 peer: rclpy on Fast DDS in another process, on its own
//! `ROS_DOMAIN_ID`, the node found through an ament prefix (as `ros2 run phantom row_change`).
//!
//! Checks what the row change adds to the under-canopy pipeline (that one is tested in
//! `dds_under_canopy.rs`): its route, fixed by the first odometry pose, reaches the policy —
//! each live tick's policy output equals the same pipeline run offline on the same cloud after
//! the same pose; it drives; with the odometry stopped (clouds and IMU still coming) the
//! commands are zero within the 0.2 s odometry timeout; SIGINT ends with a zero command.
mod common;

use common::install;

use phantom_msgs::{Odometry, Quaternion};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};
use serde_json::Value;

#[test]
fn row_change_drives_on_its_route_from_an_rclpy_peer_and_stops_without_odometry() {
    let dir_guard = common::TestDir::new("dds-rc");
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);

    // Known-weight models with the row change's default contract (3 × 64 × 64 + waypoint).
    let fixture = Fixture::for_task(
        Task::ROW_CHANGE,
        Variant::Lpc,
        false,
        &FixtureSizes::realistic(),
        8,
    );
    let models = common::write_models(&dir, &fixture);
    let params = common::write_model_params(&dir, "row_change", &models);

    let domain = 20 + (std::process::id() + 101) % 200;
    let r = common::run_grid_node_peer(&dir, "row_change", 4, &params, domain, &prefix);
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(r["exe"]
        .as_str()
        .unwrap_or_default()
        .ends_with("row_change"));
    let cmds = r["cmds"].as_array().expect("cmds");
    let phase = |p: &str| cmds.iter().filter(move |c| c[3] == p).collect::<Vec<_>>();

    // 1. It drives: it ticked at 10 Hz, ≥ 95% of its commands arrived, and not all are zero.
    common::assert_live_commands(&r, 0.9, stderr);
    let live = phase("live");
    assert!(
        live.iter().any(|c| c[1] != 0.0 || c[2] != 0.0),
        "the live phase never moved"
    );

    // 2. The policy saw the route: the peer's odometry is the identity pose, so the route is
    //    fixed there; offline, the same pose then the same cloud give the same policy output.
    let settings = GridPolicySettings::default();
    let config = settings.policy_config(Task::ROW_CHANGE).expect("config");
    let sent = common::peer_sent_clouds(&r);
    let mut compared = 0;
    for s in r["statuses"].as_array().expect("statuses") {
        if s[1] != "live" {
            continue;
        }
        let st: Value = serde_json::from_str(s[2].as_str().expect("text")).expect("status");
        let (Some(stamp), Some(got)) = (st["grid_stamp_ns"].as_u64(), st["policy"].as_array())
        else {
            continue;
        };
        let Some(&k) = sent.get(&stamp) else { continue };
        let policy =
            Policy::from_bytes(&fixture.encoder_bytes(), &fixture.decoder_bytes(), &config)
                .expect("policy");
        let mut offline =
            GridPolicyPipeline::new(&settings, Task::ROW_CHANGE, policy).expect("pipeline");
        let mut odom = Odometry::default();
        odom.pose.pose.orientation = Quaternion::from_yaw(0.0);
        offline.on_odom(&odom, stamp);
        let data = std::fs::read(dir.join(format!("cloud_{k}.bin"))).expect("cloud blob");
        offline
            .on_cloud(&common::peer_cloud(data, stamp), stamp)
            .expect("offline cloud");
        let (cycle, err) = offline.tick(stamp);
        assert!(err.is_none(), "offline policy failed: {err:?}");
        common::assert_same_policy(got, cycle.policy.expect("offline policy ran"), stamp);
        compared += 1;
        if compared == 10 {
            break;
        }
    }
    assert_eq!(compared, 10, "too few live ticks to compare with offline");

    // 3. No odometry: zero commands once the 0.2 s odometry timeout has passed.
    common::assert_zero_after(&phase("no_odom"), 0.2, "the odometry was stale");

    // 4. SIGINT: zero command, clean exit.
    assert_eq!(r["exit_code"], 0, "node exit code; stderr:\n{stderr}");
    let last = cmds.last().expect("some command");
    assert!(last[1] == 0.0 && last[2] == 0.0, "last command {last:?}");
}
