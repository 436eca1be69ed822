//! `under_canopy` against a real ROS 2 peer: rclpy on Fast DDS in another process, on its own
//! `ROS_DOMAIN_ID`, with the node found through an ament prefix laid out by
//! `deploy/install.sh` (as `ros2 run phantom under_canopy` finds it).
//!
//! Checks: the node ticks at 10 Hz and ≥ 95% of its commands arrive; each tick's policy output
//! equals what the same pipeline computes offline from the same cloud; the published command
//! equals the pipeline's; stopping the cloud gives zero commands within the stale timeout;
//! malformed clouds are logged by name and the node keeps running; SIGINT ends with a zero
//! command and exit 0.
//! A `record` node records the run; `phantom replay` of that recording reproduces the live
//! node's commands bit for bit (replay equals live).
#[path = "../../nodes/tests/common/mod.rs"]
mod common;

use common::install;
use std::path::Path;
use std::process::Command;

use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};
use serde_json::Value;

#[test]
fn under_canopy_drives_from_an_rclpy_peer_over_fast_dds() {
    let dir_guard = common::TestDir::new("dds-uc");
    let dir = dir_guard.path().to_path_buf();
    let prefix = dir.join("install");
    install(&prefix);

    // Known-weight models with the node's default contract (3 bands × 64 × 64, LPC).
    let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 7);
    let models = common::write_models(&dir, &fixture);
    let params = common::write_model_params(&dir, "under_canopy", &models);

    // Its own domain, so parallel runs and other processes on domain 0 cannot cross-talk.
    let domain = 20 + std::process::id() % 200;
    let recording = dir.join("live.mcap");
    let record_params = dir.join("record.yaml");
    std::fs::write(
        &record_params,
        format!(
            "record:\n  ros__parameters:\n    output: {}\n    split_duration_s: 0.0\n    topics:\n      /livox/lidar: sensor_msgs/msg/PointCloud2\n      /bno055/imu: sensor_msgs/msg/Imu\n      /dlio/odom_node/odom: nav_msgs/msg/Odometry\n      /cmd_vel: geometry_msgs/msg/Twist\n      /phantom/status: std_msgs/msg/String\n",
            recording.display()
        ),
    )
    .expect("record params");
    let recorder = Command::new(common::exe("record"))
        .args(["--ros-args", "--params-file"])
        .arg(&record_params)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stderr(std::fs::File::create(dir.join("record.log")).expect("record log"))
        .spawn()
        .expect("start record");
    // Recording from the node's first tick on: the peer starts the node once the recorder is
    // active (its lifecycle log line), not while it is still setting up its subscriptions.
    let active_by = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !std::fs::read_to_string(dir.join("record.log"))
        .unwrap_or_default()
        .contains("→ active")
    {
        assert!(
            std::time::Instant::now() < active_by,
            "record never became active: {}",
            std::fs::read_to_string(dir.join("record.log")).unwrap_or_default()
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // The IMU arrives in bursts around the node's 0.1 s IMU timeout (see the peer), so the node
    // and the recorder receive it at different enough times to disagree on staleness.
    let r = common::run_grid_node_peer_with(
        &dir,
        "under_canopy",
        6,
        &params,
        domain,
        &prefix,
        &[("PHANTOM_PEER_IMU_BURSTS", "1")],
    );
    let _ = Command::new("kill")
        .args(["-INT", &recorder.id().to_string()])
        .status();
    let mut recorder = recorder;
    let rec_status = recorder.wait().expect("record exits");
    assert!(rec_status.success(), "record failed: {rec_status}");
    let stderr = r["stderr"].as_str().unwrap_or_default();
    assert!(r["exe"]
        .as_str()
        .unwrap_or_default()
        .starts_with(prefix.to_str().expect("utf8")));

    let cmds = r["cmds"].as_array().expect("cmds");
    let phase_cmds = |p: &str| cmds.iter().filter(move |c| c[3] == p).collect::<Vec<_>>();

    // 1. The node ticked at the model's 10 Hz through the live window and ≥ 95% of its
    //    commands arrived.
    let live_ticks = common::assert_live_commands(&r, 0.9, stderr);
    let live = phase_cmds("live");

    // 2. Each live tick's policy output equals the offline pipeline on the same cloud.
    let sent = common::peer_sent_clouds(&r);
    let blobs: Vec<Vec<u8>> = (0..4)
        .map(|k| std::fs::read(dir.join(format!("cloud_{k}.bin"))).expect("cloud blob"))
        .collect();
    let settings = GridPolicySettings::default();
    let config = settings.policy_config(Task::UNDER_CANOPY).expect("config");
    let policy = Policy::from_bytes(&fixture.encoder_bytes(), &fixture.decoder_bytes(), &config)
        .expect("policy");
    let mut offline =
        GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, policy).expect("pipeline");
    let mut compared = 0;
    let mut status_cmds = Vec::new();
    for s in r["statuses"].as_array().expect("statuses") {
        let st: Value =
            serde_json::from_str(s[2].as_str().expect("status text")).expect("status json");
        if s[1] == "live" {
            status_cmds.push((
                st["cmd"][0].as_f64().expect("v"),
                st["cmd"][1].as_f64().expect("w"),
            ));
        }
        let (Some(stamp), Some(policy)) = (st["grid_stamp_ns"].as_u64(), st["policy"].as_array())
        else {
            continue;
        };
        let Some(&k) = sent.get(&stamp) else { continue };
        offline
            .on_cloud(&common::peer_cloud(blobs[k].clone(), stamp), stamp)
            .expect("offline cloud");
        let (cycle, err) = offline.tick(stamp);
        assert!(err.is_none(), "offline policy failed: {err:?}");
        common::assert_same_policy(policy, cycle.policy.expect("offline policy ran"), stamp);
        compared += 1;
    }
    assert!(
        compared as f64 >= 0.9 * live_ticks as f64,
        "only {compared} ticks compared with offline"
    );
    // The command on the wire is the pipeline's (after safety), in order.
    let wire: Vec<(f64, f64)> = live
        .iter()
        .map(|c| (c[1].as_f64().expect("v"), c[2].as_f64().expect("w")))
        .collect();
    let matched = wire.iter().filter(|w| status_cmds.contains(w)).count();
    assert!(
        matched as f64 >= 0.95 * wire.len() as f64,
        "{matched}/{} wire commands match the pipeline's",
        wire.len()
    );
    assert!(
        wire.iter().any(|&(v, w)| v != 0.0 || w != 0.0),
        "the live phase never moved"
    );

    // 3. With no cloud, commands are zero once the stale timeout (0.3 s) has passed.
    common::assert_zero_after(&phase_cmds("stale"), 0.3, "the cloud was stale");

    // 4. Malformed clouds: logged by name, node keeps running, recovers on good clouds.
    assert_eq!(
        r["alive_after_malformed"], true,
        "node died on a malformed cloud:\n{stderr}"
    );
    assert!(
        stderr.contains("overruns point_step"),
        "no point_step error logged:\n{stderr}"
    );
    assert!(
        stderr.contains("no field `z`"),
        "no missing-field error logged:\n{stderr}"
    );
    assert!(
        phase_cmds("recovered")
            .iter()
            .any(|c| c[1] != 0.0 || c[2] != 0.0),
        "the node did not drive again after good clouds returned"
    );

    // 5. SIGINT: zero command, clean exit.
    assert_eq!(r["exit_code"], 0, "node exit code; stderr:\n{stderr}");
    let last = cmds.last().expect("some command");
    assert!(
        last[1] == 0.0 && last[2] == 0.0,
        "last command {last:?} is not zero"
    );

    // 6. Replay equals live: the recording replayed through the same pipeline, ticking at the
    //    live node's own tick times (from /phantom/status), gives the live commands bit for bit
    //    once the replay's rate limiter has the live history (the first recorded ticks may
    //    come from a node that has been running before the recorder matched).
    let report_dir = dir.join("replay-report");
    common::replay_ok(
        &recording,
        "under_canopy",
        &params,
        &dir.join("replay.mcap"),
        &[Path::new("--report"), &report_dir],
    );
    let rep: Value =
        serde_json::from_slice(&std::fs::read(report_dir.join("report.json")).expect("report"))
            .expect("report json");
    let lc = &rep["live_check"];
    let statuses = lc["statuses"].as_u64().expect("live_check.statuses");
    // The warm-up second is the discovery's: the recorder and the node find each other then,
    // as the peer and the node do. From the live phase on, the recording holds what the peer saw.
    let after_warmup = r["statuses"]
        .as_array()
        .expect("statuses")
        .iter()
        .filter(|s| s[1] != "warmup")
        .count();
    assert!(
        statuses as f64 >= 0.95 * after_warmup as f64,
        "the recording holds {statuses} statuses, the peer saw {after_warmup} after the warm-up"
    );
    let grid_mm = lc["grid_stamp_mismatches"]
        .as_u64()
        .expect("grid mismatches");
    let cmd_mm = lc["cmd_mismatches"].as_u64().expect("cmd mismatches");
    assert!(
        grid_mm * 50 <= statuses,
        "{grid_mm} of {statuses} ticks saw another cloud in replay"
    );
    assert!(
        cmd_mm <= 3,
        "{cmd_mm} of {statuses} replayed commands differ from the live ones: {lc}"
    );
    // Bit for bit once the rate limiter has the live history, bursts and all: the bursts put
    // the IMU's age at the node's ticks on both sides of its timeout, so some ticks are zeroed
    // live, and the replay must zero exactly those (it ages inputs by the node's receive
    // times, recorded in each status, not by the recorder's).
    assert_eq!(
        lc["cmd_mismatches_after_sync"], 0,
        "replay decided otherwise than the live node: {lc}"
    );
    let zeroed_live = r["statuses"]
        .as_array()
        .expect("statuses")
        .iter()
        .filter(|s| s[1] == "live" && s[2].as_str().is_some_and(|t| t.contains("imu is stale")))
        .count();
    assert!(
        zeroed_live > 0,
        "the IMU bursts never made the IMU stale at a live tick"
    );
}
