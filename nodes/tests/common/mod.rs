//! Shared by the integration tests of the robot's package (`nodes/tests/`) and of the
//! workstation's tools (`tools/tests/`, which include this file by path): where the repo, its
//! Python venv and the built executables are, and scratch folders that do not outlive the test.
#![allow(dead_code)]
#[path = "../../../tests/support/venv.rs"]
mod venv;
use std::path::{Path, PathBuf};
pub use venv::{python, repo};

/// The yaw gain `phantom sysid` finds in `bags/sysid_grass.mcap` (MuJoCo, seed 1, `--field`;
/// bags/README.md) and its 95 % interval, as the README states them: 0.361 [0.358, 0.366].
/// The uncalibrated twin's 0.7 is far outside.
pub const GRASS_YAW_GAIN_CI95: [f64; 2] = [0.358, 0.366];

/// This build's output folder (`target/<profile>`): a test binary runs from its `deps/`.
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    exe.parent()
        .and_then(Path::parent)
        .expect("a test binary lives in target/<profile>/deps/")
        .to_path_buf()
}

/// Executable `name` of this build. The robot's nodes (package `phantom`) and the `phantom`
/// command line (package `phantom_tools`) are different packages, so a test of one finds the
/// other's binaries here: `cargo test --workspace` (tests/run.sh) builds both.
pub fn exe(name: &str) -> PathBuf {
    let path = target_dir().join(name);
    let package = match name {
        "phantom" => "phantom_tools",
        "phantom-train" => "phantom_train",
        _ => "phantom",
    };
    assert!(
        path.is_file(),
        "{} missing: build it first (`cargo build -p {package} --bins`) or run the workspace's \
         tests (`cargo test --workspace`)",
        path.display()
    );
    path
}

/// Lays out the ament prefix at `prefix` with deploy/install.sh from this build's binaries
/// (hard-linked, as `--from-target` does), the way `ros2 run phantom ...` finds them.
pub fn install(prefix: &Path) {
    let status = std::process::Command::new("bash")
        .arg(repo().join("deploy/install.sh"))
        .arg("--from-target")
        .arg(target_dir())
        .arg(prefix)
        .status()
        .expect("run install.sh");
    assert!(status.success(), "deploy/install.sh failed");
}

/// Runs `phantom sysid ARGS --json <json>` (printing its log), asserts that it succeeded and
/// returns the report and the log.
pub fn sysid_report<S: AsRef<std::ffi::OsStr>>(
    args: &[S],
    json: &Path,
) -> (serde_json::Value, String) {
    let out = std::process::Command::new(exe("phantom"))
        .arg("sysid")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .expect("run phantom");
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stderr}");
    assert!(out.status.success(), "{stderr}");
    let r = serde_json::from_str(&std::fs::read_to_string(json).expect("report")).expect("json");
    (r, stderr.into_owned())
}

/// The entry of effect `name` in a sysid report's `effects`.
pub fn report_effect<'a>(r: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    r["effects"].as_array()?.iter().find(|e| e["name"] == name)
}

/// In a `phantom doctor` table: the status column of the row whose check is `check`, and its
/// detail.
pub fn status_of<'a>(table: &'a str, check: &str) -> (&'a str, &'a str) {
    for line in table.lines() {
        if let Some(rest) = line.strip_prefix(check) {
            if rest.starts_with("  ") {
                let rest = rest.trim_start();
                let (status, detail) = rest.split_once(' ').unwrap_or((rest, ""));
                return (status, detail.trim());
            }
        }
    }
    panic!("no row `{check}` in\n{table}");
}

/// `$TMPDIR/phantom-NAME-PID`, emptied on creation and removed when dropped. It must go: an
/// installed test prefix hard-links the build's binaries, so a leftover one keeps every
/// replaced binary's blocks on disk (gigabytes per run). A failing test keeps it for
/// inspection and says where it is; `PHANTOM_KEEP_TEST_DIRS=1` keeps it always.
pub struct TestDir(PathBuf);

impl TestDir {
    /// Creates the folder for test `name`.
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("phantom-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("PHANTOM_KEEP_TEST_DIRS").is_some() {
            eprintln!(
                "kept {} (remove it when done: it may hard-link build outputs)",
                self.0.display()
            );
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes a fixture's `encoder.onnx` and `decoder.onnx` into `dir/models` and returns it.
pub fn write_models(dir: &Path, fixture: &phantom_policy::fixtures::Fixture) -> PathBuf {
    let models = dir.join("models");
    std::fs::create_dir_all(&models).expect("models dir");
    std::fs::write(models.join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(models.join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    models
}

/// The cloud the rclpy peer (`tests/python/dds_under_canopy_peer.py`) sent: its saved Livox
/// point data with the peer's stamp and layout.
pub fn peer_cloud(data: Vec<u8>, stamp_ns: u64) -> phantom_msgs::PointCloud2 {
    let width = (data.len() / 26) as u32;
    phantom_msgs::PointCloud2 {
        header: phantom_msgs::Header {
            stamp: phantom_msgs::Time::from_nanos(stamp_ns),
            frame_id: "livox_frame".into(),
        },
        height: 1,
        width,
        fields: phantom_msgs::livox_cloud::livox_fields(),
        is_bigendian: false,
        point_step: 26,
        row_step: 26 * width,
        data,
        is_dense: true,
    }
}

/// A live node's policy output (its `/phantom/status` `policy` array) equals the offline
/// pipeline's within 1e-6.
pub fn assert_same_policy(
    live: &[serde_json::Value],
    offline: phantom_policy::PolicyOutput,
    stamp_ns: u64,
) {
    let got = [
        live[0].as_f64().expect("v") as f32,
        live[1].as_f64().expect("w") as f32,
    ];
    assert!(
        (got[0] - offline.v_m_s).abs() <= 1e-6 && (got[1] - offline.omega_rad_s).abs() <= 1e-6,
        "cloud {stamp_ns}: live policy {got:?} vs offline ({}, {})",
        offline.v_m_s,
        offline.omega_rad_s
    );
}

/// Writes `dir/params.yaml` pointing `node` at `models` and returns it.
pub fn write_model_params(dir: &Path, node: &str, models: &Path) -> PathBuf {
    let params = dir.join("params.yaml");
    std::fs::write(
        &params,
        format!(
            "{node}:\n  ros__parameters:\n    model_dir: {}\n",
            models.display()
        ),
    )
    .expect("params");
    params
}

/// The rclpy peer's `sent_clouds`: stamp (ns) → which of its saved clouds it sent.
pub fn peer_sent_clouds(r: &serde_json::Value) -> std::collections::HashMap<u64, usize> {
    r["sent_clouds"]
        .as_array()
        .expect("sent")
        .iter()
        .map(|s| {
            (
                s[0].as_u64().expect("stamp"),
                s[1].as_u64().expect("k") as usize,
            )
        })
        .collect()
}

/// The peer's `cmds` rows of one phase (`[t_s, v, ω, phase]`) are all zero once `timeout_s`
/// (+ 0.15 s for delivery) has passed since the phase began, and there are some.
pub fn assert_zero_after(cmds: &[&serde_json::Value], timeout_s: f64, what: &str) {
    let t0 = cmds.first().map_or(0.0, |c| c[0].as_f64().unwrap_or(0.0));
    let late: Vec<_> = cmds
        .iter()
        .filter(|c| c[0].as_f64().unwrap_or(0.0) > t0 + timeout_s + 0.15)
        .collect();
    assert!(!late.is_empty(), "no commands while {what}");
    assert!(
        late.iter().all(|c| c[1] == 0.0 && c[2] == 0.0),
        "non-zero command while {what}: {late:?}"
    );
}

/// The live window of a peer run: the node ticked at its 10 Hz and its commands arrived.
///
/// Two separate claims, each judged by the node's own tick times (the `t_ns` of the statuses it
/// published in the window), so a starved test machine and a lossy transport are told apart:
/// the node ticked ≥ `min_rate_fraction` of 10 Hz (it drops a tick rather than burst when it was
/// held off the CPU for a whole period), and ≥ 95 % of its ticks' commands reached the peer
/// (one command may fall on either side of the window's ends, as the peer labels them when
/// they arrive). Returns the node's ticks in the window.
pub fn assert_live_commands(r: &serde_json::Value, min_rate_fraction: f64, stderr: &str) -> usize {
    let window = r["live_window"].as_array().expect("window");
    let (t0, t1) = (
        window[0].as_f64().unwrap_or(0.0),
        window[1].as_f64().unwrap_or(0.0),
    );
    let live_s = t1 - t0;
    let ticks = r["statuses"]
        .as_array()
        .expect("statuses")
        .iter()
        .filter_map(|s| {
            let st: serde_json::Value = serde_json::from_str(s[2].as_str()?).ok()?;
            st["t_ns"].as_u64()
        })
        .filter(|&t| (t0..t1).contains(&(t as f64 * 1e-9)))
        .count();
    let cmds = r["cmds"]
        .as_array()
        .expect("cmds")
        .iter()
        .filter(|c| c[3] == "live")
        .count();
    let expected = live_s * 10.0;
    assert!(
        ticks as f64 >= min_rate_fraction * expected,
        "the node ticked {ticks} times in {live_s:.2} s, expected ≥ {min_rate_fraction} × {expected:.0}; node stderr:\n{stderr}"
    );
    assert!(
        cmds as f64 >= 0.95 * ticks as f64 - 1.0,
        "{cmds} commands arrived of the node's {ticks} ticks in {live_s:.2} s; node stderr:\n{stderr}"
    );
    ticks
}

/// Runs the rclpy peer `tests/python/dds_under_canopy_peer.py` against `node` (found under
/// the ament `prefix`) for `live_s` of live inputs on `domain`; returns what it saw.
pub fn run_grid_node_peer(
    dir: &Path,
    node: &str,
    live_s: u32,
    params: &Path,
    domain: u32,
    prefix: &Path,
) -> serde_json::Value {
    run_grid_node_peer_with(dir, node, live_s, params, domain, prefix, &[])
}

/// As [`run_grid_node_peer`], with extra environment for the peer (e.g.
/// `PHANTOM_PEER_IMU_BURSTS=1`).
pub fn run_grid_node_peer_with(
    dir: &Path,
    node: &str,
    live_s: u32,
    params: &Path,
    domain: u32,
    prefix: &Path,
    env: &[(&str, &str)],
) -> serde_json::Value {
    let out = dir.join("peer.json");
    let status = std::process::Command::new(python())
        .envs(env.iter().copied())
        .arg(repo().join("tests/python/dds_under_canopy_peer.py"))
        .arg(&out)
        .arg(dir)
        .arg(live_s.to_string())
        .arg(params)
        .env("PHANTOM_NODE", node)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("AMENT_PREFIX_PATH", prefix)
        .env("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        .status()
        .expect("run the rclpy peer");
    assert!(status.success(), "the rclpy peer failed");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("peer output")).expect("json");
    assert_eq!(
        r["discovered"].as_bool(),
        Some(true),
        "rclpy never saw /cmd_vel; node stderr:\n{}",
        r["stderr"].as_str().unwrap_or_default()
    );
    r
}

/// The known linear waypoint controller ([`phantom_policy::fixtures::Fixture::waypoint_linear`])
/// as `encoder.onnx` and `decoder.onnx` in `dir`.
pub fn write_waypoint_models(dir: &Path) {
    let f = phantom_policy::fixtures::Fixture::waypoint_linear();
    std::fs::write(dir.join("encoder.onnx"), f.encoder_bytes()).expect("encoder");
    std::fs::write(dir.join("decoder.onnx"), f.decoder_bytes()).expect("decoder");
}

/// Starts `record` with `params` on `domain`, its log in `log`, and waits until it is active
/// (so a node started next is recorded from its first message).
pub fn start_record(params: &Path, domain: u32, log: &Path) -> std::process::Child {
    let recorder = std::process::Command::new(exe("record"))
        .args(["--ros-args", "--params-file"])
        .arg(params)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stderr(std::fs::File::create(log).expect("record log"))
        .spawn()
        .expect("start record");
    let active_by = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !std::fs::read_to_string(log)
        .unwrap_or_default()
        .contains("→ active")
    {
        assert!(
            std::time::Instant::now() < active_by,
            "record never became active"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    recorder
}

/// Runs `phantom replay BAG --node NODE --params PARAMS --out OUT` with `extra` arguments after
/// them and asserts that it succeeded; its log.
pub fn replay_ok(bag: &Path, node: &str, params: &Path, out: &Path, extra: &[&Path]) -> String {
    let replay = std::process::Command::new(exe("phantom"))
        .arg("replay")
        .arg(bag)
        .args(["--node", node, "--params"])
        .arg(params)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("phantom replay");
    let stderr = String::from_utf8_lossy(&replay.stderr).into_owned();
    assert!(replay.status.success(), "phantom replay failed: {stderr}");
    stderr
}
