//! `phantom doctor`: on the robot, checks what the navigation node needs before it drives.
//!
//! Params and models are loaded exactly as the node loads them (same params structs, same
//! `Policy::load` contract check); the sensor topics are watched for a few seconds over DDS
//! (type on the graph, message rate, header stamps against this machine's clock); `/cmd_vel`'s
//! type on the graph is compared with what the node will publish (a base that subscribes
//! TwistStamped never hears a Twist); and the kernel socket buffers are compared with what a
//! 520 KB cloud needs. Prints one table of OK / WARN / FAIL rows; any FAIL makes the exit code
//! non-zero, so `phantom doctor && ros2 launch ...` is a usable guard.
use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Result};
use phantom_core::safety::{SafetyInput, SafetySettings};
use phantom_msgs::{Imu, Odometry, PointCloud2, RosMessage, Twist, TwistStamped};
use phantom_policy::{NodeKind, Policy, PolicyConfig, Task};

use crate::node_choice::{NodeChoice, Spelling};

use phantom::dds::{sensor_qos, RosNode};
use phantom::record_node::RecordParams;
use phantom::{install_layout, params, ros_args::RosArgs};

/// Arguments of `phantom doctor`.
#[derive(Debug, clap::Args)]
pub struct DoctorArgs {
    /// The navigation node whose params, models and inputs to check.
    #[arg(long, default_value = "under_canopy", value_parser = doctor_nodes())]
    pub mode: NodeChoice,
    /// How long to listen to the topics, s.
    #[arg(long, default_value_t = 3.0)]
    pub listen_s: f64,
    /// The node's ROS arguments (`--ros-args --params-file F -p k:=v -r from:=to`), as the
    /// launch file passes them. Without `--params-file`, the installed
    /// `share/phantom/params/<mode>.yaml` is used, as the launch file does.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

/// The navigation nodes the doctor checks: every task's, and the field node.
fn doctor_nodes() -> impl clap::builder::TypedValueParser<Value = NodeChoice> {
    NodeChoice::value_parser(NodeChoice::tasks_and(&[NodeChoice::Field]), Spelling::Node)
}

/// A row's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Status {
    /// Fine.
    Ok,
    /// Works, but not as it should on the robot.
    Warn,
    /// The node will not work (or not safely) like this.
    Fail,
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Ok => "OK",
            Self::Warn => "WARN",
            Self::Fail => "FAIL",
        })
    }
}

/// One line of the report.
#[derive(Debug, Clone)]
pub struct Row {
    /// What was checked.
    pub check: String,
    /// Its verdict.
    pub status: Status,
    /// What was found (and, when not OK, what to do).
    pub detail: String,
}

fn row(check: impl Into<String>, status: Status, detail: impl Into<String>) -> Row {
    Row {
        check: check.into(),
        status,
        detail: detail.into(),
    }
}

/// Clock and rate thresholds. Why these numbers: a Livox stamp is the scan start, so a healthy
/// cloud arrives ~0.1–0.2 s after its stamp; half a second means a clock offset (no PTP/NTP
/// between the lidar or DLIO host and this one), and beyond 2 s the bag's publish times and
/// any stamp-based fusion are wrong.
const STAMP_WARN_S: f64 = 0.5;
const STAMP_FAIL_S: f64 = 2.0;
/// A topic below this fraction of its nominal rate starves the node (or its safety timeout).
const RATE_WARN_FRACTION: f64 = 0.8;
/// A machine clock before this (ns since the epoch, 2024-01-01) was never set: a Pi has no
/// real-time clock and boots at the last saved time until NTP answers.
const SANE_EPOCH_NS: u64 = 1_704_067_200_000_000_000;
/// What RustDDS asks for as SO_RCVBUF/SO_SNDBUF, and deploy/sysctl/60-phantom-dds.conf sets.
const SOCKET_BUFFER_WANT: u64 = 8 * 1024 * 1024;
/// Below this a 520 KB cloud burst (plus a late reader) does not fit.
const SOCKET_BUFFER_MIN: u64 = 4 * 1024 * 1024;

/// What the doctor knows about one input topic.
#[derive(Debug)]
struct Input {
    which: SafetyInput,
    /// Name as the node uses it (after remaps).
    name: String,
    type_name: &'static str,
    nominal_hz: f64,
    required: bool,
    /// (receive time, header stamp) of each message, ns.
    seen: Vec<(u64, u64)>,
}

/// Runs the doctor and prints its table; an error when any row is FAIL.
pub fn run(a: DoctorArgs) -> Result<()> {
    let rows = diagnose(&a)?;
    print!("{}", table(&rows));
    let fails = rows.iter().filter(|r| r.status == Status::Fail).count();
    let warns = rows.iter().filter(|r| r.status == Status::Warn).count();
    println!(
        "{fails} FAIL, {warns} WARN, {} OK",
        rows.len() - fails - warns
    );
    if fails > 0 {
        bail!("{fails} check(s) failed");
    }
    Ok(())
}

/// The rows as an aligned text table.
pub fn table(rows: &[Row]) -> String {
    let w = rows.iter().map(|r| r.check.len()).max().unwrap_or(5).max(5);
    let mut out = format!("{:<w$}  {:<7}DETAIL\n", "CHECK", "STATUS");
    for r in rows {
        out.push_str(&format!(
            "{:<w$}  {:<7}{}\n",
            r.check,
            r.status.to_string(),
            r.detail
        ));
    }
    out
}

/// The node's params and the model contract they imply, or the rows saying why not.
struct NodeConfig {
    model_dir: String,
    config: PolicyConfig,
    safety: SafetySettings,
    stamped_cmd_vel: bool,
}

fn load_node_config(node: NodeChoice, args: &RosArgs, rows: &mut Vec<Row>) -> Option<NodeConfig> {
    let mode = node.name();
    let check = format!("params {mode}");
    let files = args
        .params_files
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let loaded: Result<NodeConfig> = (|| {
        Ok(match node {
            NodeChoice::Task(task) => match task.spec().node {
                NodeKind::WaypointPolicy => {
                    let (p, _) = phantom::waypoint_node::configure(args)?;
                    let settings = p.pipeline();
                    NodeConfig {
                        model_dir: p.model_dir.clone(),
                        config: settings.policy_config()?,
                        safety: settings.safety,
                        stamped_cmd_vel: p.stamped_cmd_vel,
                    }
                }
                NodeKind::GridPolicy => {
                    let c = phantom::grid_policy_node::configure(task, mode, args, None)?;
                    let p = c.params;
                    let settings = p.pipeline_settings();
                    NodeConfig {
                        model_dir: c.model_dir.display().to_string(),
                        config: settings.policy_config(task)?,
                        safety: settings.safety_for(task),
                        stamped_cmd_vel: p.stamped_cmd_vel,
                    }
                }
            },
            NodeChoice::Field => {
                // Both models load and agree on the grid (configure_field checks); the inputs
                // are the row change's (odometry too), the model row the under-canopy one.
                let c = phantom::field_node::configure_field(mode, args)?;
                phantom::field_node::pipeline_of(&c)?;
                NodeConfig {
                    model_dir: c.row.model_dir.display().to_string(),
                    config: c.row.settings.policy_config(Task::UNDER_CANOPY)?,
                    safety: c.turn.settings.safety_for(Task::ROW_CHANGE),
                    stamped_cmd_vel: c.params.stamped_cmd_vel,
                }
            }
            NodeChoice::NmpcExpert | NodeChoice::Twin | NodeChoice::Record => {
                anyhow::bail!("the doctor checks the navigation nodes, not the {mode} node")
            }
        })
    })();
    match loaded {
        Ok(c) => {
            let from = if files.is_empty() {
                "defaults only".into()
            } else {
                files
            };
            rows.push(row(check, Status::Ok, format!("from {from}")));
            Some(c)
        }
        Err(e) => {
            rows.push(row(
                check,
                Status::Fail,
                phantom::error_text::anyhow_chain(&e),
            ));
            None
        }
    }
}

fn check_models(c: &NodeConfig, rows: &mut Vec<Row>) {
    let Some(dir) = install_layout::resolve(&c.model_dir, "models") else {
        rows.push(row(
            "models",
            Status::Fail,
            format!(
                "model_dir {:?} not found (searched {:?}/models)",
                c.model_dir,
                install_layout::share_dirs()
            ),
        ));
        return;
    };
    match Policy::load(
        &dir.join("encoder.onnx"),
        &dir.join("decoder.onnx"),
        &c.config,
    ) {
        Ok(policy) => {
            let rate = policy.control_rate_hz();
            let status = if rate.is_finite() && rate > 0.0 && rate <= 1000.0 {
                Status::Ok
            } else {
                Status::Fail
            };
            rows.push(row(
                "models",
                status,
                format!(
                    "{}: {:?}{}, obs {}, {rate} Hz, contract matches the params",
                    dir.display(),
                    policy.variant(),
                    if policy.conditioned() {
                        " conditioned"
                    } else {
                        ""
                    },
                    policy.obs_dim()
                ),
            ));
        }
        Err(e) => rows.push(row(
            "models",
            Status::Fail,
            format!("{}: {e}", dir.display()),
        )),
    }
}

fn check_record_params(rows: &mut Vec<Row>) {
    let Some(file) = install_layout::resolve("record.yaml", "params") else {
        rows.push(row(
            "params record",
            Status::Warn,
            "no record.yaml installed: record runs on its defaults",
        ));
        return;
    };
    let args = RosArgs {
        params_files: vec![file.clone()],
        ..RosArgs::default()
    };
    match params::load::<RecordParams>("record", &args) {
        Ok(p) => {
            let supported = phantom_msgs::any::supported_type_names();
            let unknown: Vec<_> = p
                .topics
                .iter()
                .filter(|(_, ty)| !supported.contains(&ty.as_str()))
                .map(|(t, ty)| format!("{t} ({ty})"))
                .collect();
            if unknown.is_empty() {
                rows.push(row(
                    "params record",
                    Status::Ok,
                    format!("{}: {} topics", file.display(), p.topics.len()),
                ));
            } else {
                rows.push(row(
                    "params record",
                    Status::Fail,
                    format!(
                        "{}: unsupported types: {}",
                        file.display(),
                        unknown.join(", ")
                    ),
                ));
            }
        }
        Err(e) => rows.push(row("params record", Status::Fail, e.to_string())),
    }
}

fn check_clock(rows: &mut Vec<Row>) {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let synced = Path::new("/run/systemd/timesync/synchronized").exists();
    if now < SANE_EPOCH_NS {
        rows.push(row(
            "clock",
            Status::Fail,
            format!(
                "system time is {:.0} s after 1970: never set (no NTP yet?); stamps and bags will be wrong",
                now as f64 * 1e-9
            ),
        ));
    } else {
        let sync = if synced {
            "NTP synchronized (systemd-timesyncd)"
        } else {
            "sync state unknown (no systemd-timesyncd flag; chrony users: `chronyc tracking`)"
        };
        rows.push(row(
            "clock",
            Status::Ok,
            format!("system time plausible; {sync}"),
        ));
    }
}

fn check_sysctl(rows: &mut Vec<Row>) {
    for key in ["rmem_max", "wmem_max"] {
        let path = format!("/proc/sys/net/core/{key}");
        let check = format!("net.core.{key}");
        match std::fs::read_to_string(&path).map(|s| s.trim().parse::<u64>()) {
            Ok(Ok(v)) if v >= SOCKET_BUFFER_WANT => {
                rows.push(row(check, Status::Ok, format!("{v} B")));
            }
            Ok(Ok(v)) if v >= SOCKET_BUFFER_MIN => rows.push(row(
                check,
                Status::Ok,
                format!("{v} B: holds a few clouds (RustDDS asks for {SOCKET_BUFFER_WANT} B; deploy/sysctl/60-phantom-dds.conf sets it)"),
            )),
            Ok(Ok(v)) => rows.push(row(
                check,
                Status::Warn,
                format!(
                    "{v} B < {SOCKET_BUFFER_MIN} B: 520 KB clouds get dropped; install deploy/sysctl/60-phantom-dds.conf"
                ),
            )),
            _ => rows.push(row(check, Status::Warn, format!("cannot read {path}"))),
        }
    }
}

/// The DDS topic and type names that ROS 2 uses on the wire for a ROS name and type.
fn dds_names(ros_name: &str, ros_type: &str) -> (String, String) {
    let topic = format!("rt/{}", ros_name.trim_start_matches('/'));
    let ty = match ros_type.rsplit_once('/') {
        Some((pkg_msg, name)) => format!("{}::dds_::{name}_", pkg_msg.replace('/', "::")),
        None => ros_type.to_owned(),
    };
    (topic, ty)
}

/// The types other participants use for `ros_name`, other than `want`.
fn foreign_types(graph: &[(String, String)], ros_name: &str, want: &str) -> Vec<String> {
    let (topic, want_dds) = dds_names(ros_name, want);
    let mut out: Vec<String> = graph
        .iter()
        .filter(|(t, ty)| *t == topic && *ty != want_dds)
        .map(|(_, ty)| {
            ty.replace("::dds_::", "::")
                .trim_end_matches('_')
                .replace("::", "/")
        })
        .collect();
    out.sort();
    out.dedup();
    out
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied().unwrap_or(f64::NAN)
}

fn input_rows(input: &Input, graph: &[(String, String)], listen_s: f64) -> Vec<Row> {
    let check = format!("topic {}", input.name);
    let mut rows = Vec::new();
    let n = input.seen.len();
    let foreign = foreign_types(graph, &input.name, input.type_name);
    if n == 0 {
        let (status, detail) = if !foreign.is_empty() {
            (
                Status::Fail,
                format!(
                    "on the graph as {}, expected {}",
                    foreign.join(", "),
                    input.type_name
                ),
            )
        } else {
            (
                if input.required { Status::Fail } else { Status::Warn },
                format!(
                    "no {} in {listen_s:.1} s{}: publisher missing, remap wrong, or QoS/socket buffers",
                    input.type_name,
                    if input.required { " (the node needs it to drive)" } else { " (optional for this node)" }
                ),
            )
        };
        rows.push(row(check, status, detail));
        return rows;
    }
    let span_s = match (input.seen.first(), input.seen.last()) {
        (Some(a), Some(b)) if n >= 2 => (b.0.saturating_sub(a.0)) as f64 * 1e-9,
        _ => 0.0,
    };
    let hz = if span_s > 0.0 {
        (n - 1) as f64 / span_s
    } else {
        0.0
    };
    let status = if hz >= RATE_WARN_FRACTION * input.nominal_hz {
        Status::Ok
    } else {
        Status::Warn
    };
    rows.push(row(
        check.clone(),
        status,
        format!(
            "{}, {n} msgs, {hz:.1} Hz (nominal {} Hz){}",
            input.type_name,
            input.nominal_hz,
            if status == Status::Ok {
                ""
            } else {
                ": too slow"
            }
        ),
    ));
    // Clock: how old each message's stamp is when it arrives (positive = in the past).
    let ages: Vec<f64> = input
        .seen
        .iter()
        .map(|&(recv, stamp)| (recv as f64 - stamp as f64) * 1e-9)
        .collect();
    let zero_stamps = input.seen.iter().filter(|s| s.1 == 0).count();
    let age = median(ages);
    let (status, hint) = if zero_stamps > 0 {
        (
            Status::Warn,
            format!("{zero_stamps} messages with a zero stamp"),
        )
    } else if age.abs() > STAMP_FAIL_S {
        (
            Status::Fail,
            "clocks disagree: sync the sensor/driver host (PTP/NTP)".to_owned(),
        )
    } else if age.abs() > STAMP_WARN_S {
        (
            Status::Warn,
            "large offset between stamps and this clock".to_owned(),
        )
    } else {
        (Status::Ok, String::new())
    };
    let when = if age >= 0.0 { "old" } else { "in the future" };
    rows.push(row(
        format!("stamps {}", input.name),
        status,
        format!(
            "median stamp {:.3} s {when} on arrival{}{hint}",
            age.abs(),
            if hint.is_empty() { "" } else { ": " }
        ),
    ));
    rows
}

/// Everything the doctor checks, as rows.
pub fn diagnose(a: &DoctorArgs) -> Result<Vec<Row>> {
    if !(a.listen_s.is_finite() && a.listen_s > 0.0 && a.listen_s <= 600.0) {
        bail!("--listen-s {} is not a duration in (0, 600] s", a.listen_s);
    }
    let mut args = RosArgs::parse(a.ros_args.iter().cloned())?;
    if !args.rest.is_empty() {
        bail!(
            "unexpected arguments {:?} (ROS arguments go after --ros-args)",
            args.rest
        );
    }
    let mut rows = Vec::new();
    if args.params_files.is_empty() {
        if let Some(file) = install_layout::resolve(&format!("{}.yaml", a.mode.name()), "params") {
            args.params_files.push(file);
        }
    }
    let node = load_node_config(a.mode, &args, &mut rows);
    if let Some(c) = &node {
        check_models(c, &mut rows);
    }
    check_record_params(&mut rows);
    check_clock(&mut rows);
    check_sysctl(&mut rows);

    let safety = node
        .as_ref()
        .map_or_else(SafetySettings::default, |c| c.safety.clone());
    let required = |i| safety.required_inputs.contains(&i);
    let mut inputs = vec![
        Input {
            which: SafetyInput::Cloud,
            name: args.remap("/livox/lidar"),
            type_name: PointCloud2::TYPE_NAME,
            nominal_hz: 10.0,
            required: required(SafetyInput::Cloud),
            seen: Vec::new(),
        },
        Input {
            which: SafetyInput::Imu,
            name: args.remap("/bno055/imu"),
            type_name: Imu::TYPE_NAME,
            nominal_hz: 100.0,
            required: required(SafetyInput::Imu),
            seen: Vec::new(),
        },
        Input {
            which: SafetyInput::Odom,
            name: args.remap("/dlio/odom_node/odom"),
            type_name: Odometry::TYPE_NAME,
            nominal_hz: 50.0,
            required: required(SafetyInput::Odom),
            seen: Vec::new(),
        },
    ];
    if matches!(a.mode, NodeChoice::Task(t) if t.spec().node == NodeKind::WaypointPolicy) {
        // The waypoint node reads odometry only: the lidar and IMU rows would be noise.
        inputs.retain(|i| i.which == SafetyInput::Odom);
    }

    let graph = listen(&args, a.listen_s, &mut inputs)?;
    for input in &inputs {
        rows.extend(input_rows(input, &graph, a.listen_s));
    }
    let stamped = node.as_ref().is_some_and(|c| c.stamped_cmd_vel);
    let cmd_type = if stamped {
        TwistStamped::TYPE_NAME
    } else {
        Twist::TYPE_NAME
    };
    let cmd_name = args.remap("/cmd_vel");
    let foreign = foreign_types(&graph, &cmd_name, cmd_type);
    rows.push(if foreign.is_empty() {
        row(
            format!("topic {cmd_name}"),
            Status::Ok,
            format!("no other type on the graph; the node publishes {cmd_type}"),
        )
    } else {
        row(
            format!("topic {cmd_name}"),
            Status::Fail,
            format!(
                "on the graph as {}, the node publishes {cmd_type}: set stamped_cmd_vel to match the base",
                foreign.join(", ")
            ),
        )
    });
    Ok(rows)
}

/// Subscribes to the inputs for `listen_s`, recording (receive, stamp) times, and returns the
/// graph's (DDS topic, DDS type) pairs seen by then.
fn listen(args: &RosArgs, listen_s: f64, inputs: &mut [Input]) -> Result<Vec<(String, String)>> {
    let mut ros = RosNode::start("phantom_doctor", args)?;
    let qos = sensor_qos();
    let mut cloud = None;
    let mut imu = None;
    let mut odom = None;
    for i in inputs.iter() {
        match i.which {
            SafetyInput::Cloud => cloud = Some(ros.subscribe::<PointCloud2>(&i.name, &qos)?),
            SafetyInput::Imu => imu = Some(ros.subscribe::<Imu>(&i.name, &qos)?),
            SafetyInput::Odom => odom = Some(ros.subscribe::<Odometry>(&i.name, &qos)?),
        }
    }
    let index = |w: SafetyInput| inputs.iter().position(|i| i.which == w);
    let (ci, ii, oi) = (
        index(SafetyInput::Cloud),
        index(SafetyInput::Imu),
        index(SafetyInput::Odom),
    );
    let end = Instant::now() + Duration::from_secs_f64(listen_s);
    while Instant::now() < end {
        let mut any = false;
        // An undecodable message counts as not received: the node could not use it either.
        if let (Some(sub), Some(k)) = (cloud.as_mut(), ci) {
            while let Ok(Some((m, _))) = sub.take() {
                inputs[k]
                    .seen
                    .push((ros.now_ns(), m.header.stamp.as_nanos()));
                any = true;
            }
        }
        if let (Some(sub), Some(k)) = (imu.as_mut(), ii) {
            while let Ok(Some((m, _))) = sub.take() {
                inputs[k]
                    .seen
                    .push((ros.now_ns(), m.header.stamp.as_nanos()));
                any = true;
            }
        }
        if let (Some(sub), Some(k)) = (odom.as_mut(), oi) {
            while let Ok(Some((m, _))) = sub.take() {
                inputs[k]
                    .seen
                    .push((ros.now_ns(), m.header.stamp.as_nanos()));
                any = true;
            }
        }
        if !any {
            // 1 ms: fine enough for a 100 Hz rate estimate, idle enough for a Pi.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let graph = ros
        .context()
        .discovered_topics()
        .into_iter()
        .map(|t| (t.name, t.type_name))
        .collect();
    Ok(graph)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_names_follow_the_ros2_mangling() {
        assert_eq!(
            dds_names("/livox/lidar", "sensor_msgs/msg/PointCloud2"),
            (
                "rt/livox/lidar".to_owned(),
                "sensor_msgs::msg::dds_::PointCloud2_".to_owned()
            )
        );
        let graph = vec![
            (
                "rt/cmd_vel".to_owned(),
                "geometry_msgs::msg::dds_::TwistStamped_".to_owned(),
            ),
            (
                "rt/cmd_vel".to_owned(),
                "geometry_msgs::msg::dds_::Twist_".to_owned(),
            ),
        ];
        assert_eq!(
            foreign_types(&graph, "/cmd_vel", "geometry_msgs/msg/Twist"),
            vec!["geometry_msgs/msg/TwistStamped".to_owned()]
        );
        assert!(foreign_types(&graph, "/other", "geometry_msgs/msg/Twist").is_empty());
    }

    #[test]
    fn rate_and_stamp_verdicts() {
        let s = 1_000_000_000u64;
        let mut input = Input {
            which: SafetyInput::Odom,
            name: "/odom".into(),
            type_name: "nav_msgs/msg/Odometry",
            nominal_hz: 50.0,
            required: true,
            // 5 Hz, stamps 3 s old: too slow, and clocks disagree.
            seen: (0..10)
                .map(|k| (100 * s + k * s / 5, 97 * s + k * s / 5))
                .collect(),
        };
        let rows = input_rows(&input, &[], 2.0);
        assert_eq!(rows[0].status, Status::Warn, "{rows:?}");
        assert!(rows[0].detail.contains("5.0 Hz"), "{rows:?}");
        assert_eq!(rows[1].status, Status::Fail, "{rows:?}");
        assert!(rows[1].detail.contains("3.000 s old"), "{rows:?}");
        input.seen.clear();
        let rows = input_rows(&input, &[], 2.0);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].status, Status::Fail);
        input.required = false;
        assert_eq!(input_rows(&input, &[], 2.0)[0].status, Status::Warn);
    }

    #[test]
    fn table_is_aligned() {
        let t = table(&[row("a", Status::Ok, "x"), row("longer", Status::Fail, "y")]);
        let lines: Vec<_> = t.lines().collect();
        assert_eq!(lines[1].find("OK"), lines[2].find("FAIL"));
    }
}
