//! The replay loop: bag in, pipeline ticks on bag time, bag out.
//!
//! Every message is streamed in log-time order: each is copied raw to the output, sensor
//! messages go into the pipeline with `recv_ns` = their log time (the recorder's receive time,
//! the closest thing to the live node's), and every tick time before the message's log time is
//! run first. The live tick times come from the recorded status and command topics (see
//! [`super::schedule`]), which the replay must know a little before it reaches them:
//!
//! - A finished bag (with a summary) is read once. Its statistics say which of those topics
//!   hold messages, so the schedule's source is known at the start, and the stream is read
//!   [`LOOKAHEAD_NS`] ahead of the replay so each recorded tick is learned before its time is
//!   reached (a status is logged a few ms after its tick). Reading once matters: decompressing
//!   the 520 KB clouds is most of a replay's cost, and the recorded topics share their chunks.
//! - A bag without a summary (a recorder that was killed) says nothing about its topics up
//!   front: a first pass reads the recorded topics to the end (or the damage), the second
//!   replays. Damage stops both passes at the same place (tolerant read): what was before it is
//!   replayed and written, and the damage is reported.
//!
//! Nothing wall-clock goes into the output bag (compute times are returned separately), so
//! replaying the same bag twice writes the same bytes.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use phantom_bag::{BagError, BagReader, BagWriter, Filter, QosProfile, RawTopic, WriterSettings};
use phantom_core::safety::{SafetyInput, SafetySettings};
use phantom_msgs::{
    Float32MultiArray, Header, Imu, OccupancyGrid, Odometry, PointCloud2, RosMessage, StringMsg,
    Time, Twist, TwistStamped,
};

use super::schedule::ScheduleSource;
use crate::grid_policy_node::diag_layout;
use crate::pipeline::grid_policy::GridPolicyPipeline;

/// Prefix of the replay's own output topics, so they sit beside the recorded ones.
pub const OUTPUT_PREFIX: &str = "/phantom/replay";

/// How far a single-pass replay reads ahead of the message it replays, ns: a recorded status
/// logged up to this long after its tick still schedules that tick in time.
pub const LOOKAHEAD_NS: u64 = 2_000_000_000;

/// Topic names the replay reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayTopics {
    /// Livox cloud.
    pub cloud: String,
    /// IMU.
    pub imu: String,
    /// Odometry.
    pub odom: String,
    /// The recorded command (Twist or TwistStamped) to compare against.
    pub recorded_cmd: String,
    /// The recorded node's status (JSON with `t_ns`), the preferred tick source.
    pub recorded_status: String,
}

impl Default for ReplayTopics {
    fn default() -> Self {
        Self {
            cloud: "/livox/lidar".into(),
            imu: "/bno055/imu".into(),
            odom: "/dlio/odom_node/odom".into(),
            recorded_cmd: "/cmd_vel".into(),
            recorded_status: "/phantom/status".into(),
        }
    }
}

/// Replay settings.
#[derive(Debug, Clone)]
pub struct ReplaySettings {
    /// Node name, for messages (`under_canopy`, `row_change`).
    pub node: String,
    /// Topics read.
    pub topics: ReplayTopics,
    /// Safety settings of the pipeline (which inputs are required).
    pub safety: SafetySettings,
    /// Write the replayed command as TwistStamped.
    pub stamped_cmd_vel: bool,
    /// Frame of the command and the grid.
    pub base_frame: String,
    /// Write the grid after each cloud.
    pub write_grid: bool,
    /// Ignore recorded tick times and tick on a fixed grid.
    pub force_fixed_rate: bool,
    /// Output bag layout.
    pub writer: WriterSettings,
}

/// Why a replay could not run (damage inside the bag is not an error: see [`ReplayOutcome`]).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading or writing a bag failed.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// The bag lacks a topic the node needs.
    #[error("{bag}: no topic {topic} ({type_name}), which {node} needs; the bag has: {available}")]
    MissingTopic {
        /// The bag.
        bag: PathBuf,
        /// The missing topic.
        topic: String,
        /// Its expected type.
        type_name: &'static str,
        /// Node replayed.
        node: String,
        /// Topics present, comma-separated.
        available: String,
    },
    /// A needed topic holds another type.
    #[error("{bag}: topic {topic} holds {actual}, but {node} reads {expected}")]
    WrongType {
        /// The bag.
        bag: PathBuf,
        /// The topic.
        topic: String,
        /// Its type in the bag.
        actual: String,
        /// The type the node reads.
        expected: &'static str,
        /// Node replayed.
        node: String,
    },
}

/// One replayed control tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickRecord {
    /// Bag time of the tick, ns.
    pub t_ns: u64,
    /// Command after safety (v m/s, ω rad/s).
    pub cmd: [f64; 2],
    /// Policy output before safety, when it ran.
    pub policy: Option<[f32; 2]>,
    /// Safety status text.
    pub safety: String,
    /// The safety filter zeroed the command.
    pub zeroed: bool,
    /// Stamp of the cloud the policy saw.
    pub grid_stamp_ns: Option<u64>,
    /// Input ages at the tick, s (cloud, imu, odom).
    pub ages_s: [Option<f64>; 3],
}

/// A recorded live status, for checking the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedStatus {
    /// The live tick time.
    pub t_ns: u64,
    /// The cloud stamp the live policy saw.
    pub grid_stamp_ns: Option<u64>,
    /// The live command.
    pub cmd: Option<[f64; 2]>,
}

/// Everything a replay produced besides the output bag.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// Replayed ticks, in order.
    pub ticks: Vec<TickRecord>,
    /// Compute time of each tick (pipeline only), ns, wall clock: not deterministic.
    pub compute_ns: Vec<u64>,
    /// Recorded commands (log time, v, ω).
    pub recorded_cmds: Vec<(u64, [f64; 2])>,
    /// Recorded live statuses, when the bag has them.
    pub recorded_status: Vec<RecordedStatus>,
    /// Log times of each input topic's messages.
    pub input_times: BTreeMap<String, Vec<u64>>,
    /// Odometry positions (log time, x, y).
    pub trajectory: Vec<(u64, f64, f64)>,
    /// Inputs the pipeline rejected (log time, topic, error), in order.
    pub input_errors: Vec<(u64, String, String)>,
    /// Policy failures (tick time, error).
    pub tick_errors: Vec<(u64, String)>,
    /// Where the ticks came from.
    pub schedule: ScheduleSource,
    /// Messages read from the input bag.
    pub messages_in: u64,
    /// Messages written.
    pub messages_out: u64,
    /// Log time span of the messages read, ns.
    pub span_ns: Option<(u64, u64)>,
    /// Damage met, as a sentence (replay stopped or skipped there).
    pub damage: Vec<String>,
    /// What the read passed over without checking (no data lost), as a sentence.
    pub unchecked: Vec<String>,
    /// Wall time of the whole replay (all passes, writing the output bag), s.
    pub wall_s: f64,
}

impl ReplayOutcome {
    /// Bag seconds replayed.
    pub fn bag_s(&self) -> f64 {
        self.span_ns
            .map_or(0.0, |(a, b)| b.saturating_sub(a) as f64 * 1e-9)
    }
}

fn required_topics(s: &ReplaySettings) -> Vec<(&str, &'static str)> {
    let mut need = vec![(s.topics.cloud.as_str(), PointCloud2::TYPE_NAME)];
    for input in &s.safety.required_inputs {
        let t = match input {
            SafetyInput::Cloud => continue,
            SafetyInput::Imu => (s.topics.imu.as_str(), Imu::TYPE_NAME),
            SafetyInput::Odom => (s.topics.odom.as_str(), Odometry::TYPE_NAME),
        };
        if !need.contains(&t) {
            need.push(t);
        }
    }
    need
}

fn damage_text(r: &phantom_bag::ReadReport, what: &str) -> Vec<String> {
    let mut out: Vec<String> = r
        .skipped_chunks
        .iter()
        .map(|d| {
            format!(
                "{what}: skipped a damaged chunk at byte {}: {}",
                d.offset, d.reason
            )
        })
        .collect();
    out.extend(r.damaged_indexes.iter().map(|d| {
        format!(
            "{what}: damaged message index at byte {} (its messages are intact): {}",
            d.offset, d.reason
        )
    }));
    if let Some(d) = &r.stopped {
        out.push(format!(
            "{what}: stopped at byte {} of {} ({}); replayed the {} messages before it",
            d.offset, r.file_bytes, d.reason, r.messages
        ));
    } else if !r.complete {
        out.push(format!(
            "{what}: the bag ends early (no summary): replayed its {} complete messages ({} of {} bytes)",
            r.messages, r.good_bytes, r.file_bytes
        ));
    }
    out
}

fn twist_of(m: &phantom_bag::BagMessage) -> Option<[f64; 2]> {
    let t = match m.type_name() {
        Twist::TYPE_NAME => m.decode::<Twist>().ok()?,
        TwistStamped::TYPE_NAME => m.decode::<TwistStamped>().ok()?.twist,
        _ => return None,
    };
    Some([t.linear.x, t.angular.z])
}

fn parse_status(m: &phantom_bag::BagMessage) -> Option<RecordedStatus> {
    let s = m.decode::<StringMsg>().ok()?;
    let v: serde_json::Value = serde_json::from_str(&s.data).ok()?;
    let cmd = v["cmd"]
        .as_array()
        .and_then(|a| Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?]));
    Some(RecordedStatus {
        t_ns: v["t_ns"].as_u64()?,
        grid_stamp_ns: v["grid_stamp_ns"].as_u64(),
        cmd,
    })
}

/// The labels of the diagnostics array, as the live node writes them.
/// Replays `bag` through `pipeline` into `out`.
pub fn replay(
    pipeline: &mut GridPolicyPipeline,
    bag: &Path,
    out: &Path,
    settings: &ReplaySettings,
) -> Result<ReplayOutcome, ReplayError> {
    let reader = BagReader::open(bag)?;
    let topics = &settings.topics;
    let mut types: BTreeMap<String, String> = reader
        .channels()
        .map(|c| (c.topic.clone(), c.type_name.clone()))
        .collect();
    let check = |types: &BTreeMap<String, String>| -> Result<(), ReplayError> {
        for (topic, type_name) in required_topics(settings) {
            match types.get(topic) {
                None => {
                    return Err(ReplayError::MissingTopic {
                        bag: bag.to_owned(),
                        topic: topic.to_owned(),
                        type_name,
                        node: settings.node.clone(),
                        available: types.keys().cloned().collect::<Vec<_>>().join(", "),
                    })
                }
                Some(actual) if actual != type_name => {
                    return Err(ReplayError::WrongType {
                        bag: bag.to_owned(),
                        topic: topic.to_owned(),
                        actual: actual.clone(),
                        expected: type_name,
                        node: settings.node.clone(),
                    })
                }
                Some(_) => {}
            }
        }
        Ok(())
    };
    let started = Instant::now();
    // With a summary the topics are known now: fail before reading anything.
    if reader.mcap_summary().is_some() {
        check(&types)?;
    }
    let period_ns = (1e9 / f64::from(pipeline.control_rate_hz())).round() as u64;
    let mut recorded = Recorded::new(topics);
    // A finished bag's statistics say which recorded topics hold messages: one pass.
    let counts = reader
        .mcap_summary()
        .and_then(|s| s.stats.as_ref())
        .map(|stats| {
            let count = |topic: &str| -> u64 {
                reader
                    .channels()
                    .filter(|c| c.topic == topic)
                    .map(|c| {
                        stats
                            .channel_message_counts
                            .get(&c.id)
                            .copied()
                            .unwrap_or(0)
                    })
                    .sum()
            };
            (count(&topics.recorded_status), count(&topics.recorded_cmd))
        });
    let mut damage_pass1 = None;
    let (source, window_ns) = if let Some((statuses, cmds)) = counts {
        let source = if settings.force_fixed_rate {
            TickSource::Fixed
        } else if statuses > 0 {
            TickSource::Status
        } else if cmds > 0 {
            TickSource::CmdVel
        } else {
            TickSource::Fixed
        };
        (source, LOOKAHEAD_NS)
    } else {
        // No summary: read the recorded topics to the end first.
        let pass1_topics = vec![topics.recorded_cmd.clone(), topics.recorded_status.clone()];
        let mut pass1 = reader.messages_tolerant(Filter::topics(pass1_topics))?;
        for m in pass1.by_ref() {
            recorded.learn(&m?);
        }
        for c in pass1.channels() {
            types
                .entry(c.topic.clone())
                .or_insert_with(|| c.type_name.clone());
        }
        check(&types)?;
        if !pass1.report().is_clean() {
            damage_pass1 = Some(pass1.report().clone());
        }
        let source = if settings.force_fixed_rate {
            TickSource::Fixed
        } else if !recorded.statuses.is_empty() {
            TickSource::Status
        } else if !recorded.cmds.is_empty() {
            TickSource::CmdVel
        } else {
            TickSource::Fixed
        };
        recorded.collecting = false;
        (source, 0)
    };
    recorded.schedule_from(source);

    let mut writer = BagWriter::create(out, settings.writer.clone())?;
    let reliable = [QosProfile::reliable()];
    let cmd_topic = format!("{OUTPUT_PREFIX}/cmd_vel");
    let grid_topic = format!("{OUTPUT_PREFIX}/grid");
    let diag_topic = format!("{OUTPUT_PREFIX}/diagnostics");
    let status_topic = format!("{OUTPUT_PREFIX}/status");
    if settings.stamped_cmd_vel {
        writer.add_topic::<TwistStamped>(&cmd_topic, &reliable)?;
    } else {
        writer.add_topic::<Twist>(&cmd_topic, &reliable)?;
    }
    writer.add_topic::<OccupancyGrid>(&grid_topic, &reliable)?;
    writer.add_topic::<Float32MultiArray>(&diag_topic, &reliable)?;
    writer.add_topic::<StringMsg>(&status_topic, &reliable)?;

    let mut outcome = ReplayOutcome {
        ticks: Vec::new(),
        compute_ns: Vec::new(),
        recorded_cmds: Vec::new(),
        recorded_status: Vec::new(),
        input_times: BTreeMap::new(),
        trajectory: Vec::new(),
        input_errors: Vec::new(),
        tick_errors: Vec::new(),
        schedule: match source {
            TickSource::Status => ScheduleSource::RecordedStatus {
                topic: topics.recorded_status.clone(),
            },
            TickSource::CmdVel => ScheduleSource::RecordedCmdVel {
                topic: topics.recorded_cmd.clone(),
            },
            TickSource::Fixed => ScheduleSource::FixedRate { period_ns },
        },
        messages_in: 0,
        messages_out: 0,
        span_ns: None,
        damage: Vec::new(),
        unchecked: Vec::new(),
        wall_s: 0.0,
    };
    let fixed = source == TickSource::Fixed;
    let mut next_fixed: Option<u64> = None;
    let mut fed_cloud_ns: Option<u64> = None;

    let layout = diag_layout(pipeline.latent().len().max(1));
    let mut grid_msg = OccupancyGrid::default();
    let mut copied: BTreeMap<u16, phantom_bag::TopicId> = BTreeMap::new();
    let inputs: BTreeSet<&str> = [
        topics.cloud.as_str(),
        topics.imu.as_str(),
        topics.odom.as_str(),
    ]
    .into();

    let tick_at = |t_ns: u64,
                   pipeline: &mut GridPolicyPipeline,
                   writer: &mut BagWriter,
                   outcome: &mut ReplayOutcome|
     -> Result<(), ReplayError> {
        let t0 = Instant::now();
        let (cycle, error) = pipeline.tick(t_ns);
        outcome.compute_ns.push(t0.elapsed().as_nanos() as u64);
        if let Some(e) = error {
            outcome.tick_errors.push((t_ns, e.to_string()));
        }
        let age = |i| {
            pipeline
                .safety()
                .input_age_ns(i, t_ns)
                .map(|a| a as f64 * 1e-9)
        };
        let ages_s = [
            age(SafetyInput::Cloud),
            age(SafetyInput::Imu),
            age(SafetyInput::Odom),
        ];
        let policy = cycle.policy.map(|o| [o.v_m_s, o.omega_rad_s]);
        let twist = Twist::planar(cycle.cmd.v_m_s, cycle.cmd.omega_rad_s);
        if settings.stamped_cmd_vel {
            let header = Header {
                stamp: Time::from_nanos(t_ns),
                frame_id: settings.base_frame.clone(),
            };
            writer.write(&cmd_topic, &TwistStamped { header, twist }, t_ns, t_ns)?;
        } else {
            writer.write(&cmd_topic, &twist, t_ns, t_ns)?;
        }
        let f = |x: Option<f64>| x.map_or(f32::NAN, |a| a as f32);
        // compute_ms is NaN here: wall-clock time in the bag would make replays differ.
        let mut data = vec![
            f32::NAN,
            f(ages_s[0]),
            f(ages_s[1]),
            f(ages_s[2]),
            policy.map_or(f32::NAN, |p| p[0]),
            policy.map_or(f32::NAN, |p| p[1]),
            cycle.cmd.v_m_s as f32,
            cycle.cmd.omega_rad_s as f32,
        ];
        data.extend_from_slice(pipeline.latent());
        let diag = Float32MultiArray {
            layout: layout.clone(),
            data,
        };
        writer.write(&diag_topic, &diag, t_ns, t_ns)?;
        let status = serde_json::json!({
            "t_ns": t_ns,
            "grid_stamp_ns": cycle.grid_stamp_ns,
            "policy": policy,
            "cmd": [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            "safety": cycle.status.to_string(),
            "compute_ms": null,
        });
        writer.write(
            &status_topic,
            &StringMsg {
                data: status.to_string(),
            },
            t_ns,
            t_ns,
        )?;
        outcome.messages_out += 3;
        outcome.ticks.push(TickRecord {
            t_ns,
            cmd: [cycle.cmd.v_m_s, cycle.cmd.omega_rad_s],
            policy,
            safety: cycle.status.to_string(),
            zeroed: cycle.status.is_zeroed(),
            grid_stamp_ns: cycle.grid_stamp_ns,
            ages_s,
        });
        Ok(())
    };

    let mut stream = Lookahead::new(reader.messages_tolerant(Filter::all())?, window_ns);
    while let Some(m) = stream.next(&mut recorded) {
        let m = m?;
        let t = m.log_time;
        outcome.messages_in += 1;
        outcome.span_ns = Some(match outcome.span_ns {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        // Ticks strictly before this message: at equal times inputs go first, as live.
        if fixed {
            while let Some(tick) = next_fixed.filter(|&k| k < t) {
                tick_at(tick, pipeline, &mut writer, &mut outcome)?;
                next_fixed = Some(tick + period_ns);
            }
        } else {
            while let Some(tick) = recorded.pending.first().copied().filter(|&k| k < t) {
                let saw = recorded.saw_cloud.get(&tick).copied().flatten();
                if saw.is_some() && saw > fed_cloud_ns {
                    // The live node already had a newer cloud: wait for it in the bag.
                    break;
                }
                tick_at(tick, pipeline, &mut writer, &mut outcome)?;
                recorded.pending.pop_first();
            }
        }
        let topic = m.topic();
        let cloud = if topic == topics.cloud {
            Some(m.decode::<PointCloud2>())
        } else {
            None
        };
        if let Some(Ok(c)) = &cloud {
            // Ticks that saw an older cloud than this one run before it, even if the recorder
            // logged this cloud before their tick time.
            let stamp = phantom_core::time::ns_from_time(&c.header.stamp).unwrap_or(t);
            while let Some(tick) = recorded.pending.first().copied().filter(|k| {
                recorded
                    .saw_cloud
                    .get(k)
                    .is_some_and(|saw| *saw < Some(stamp))
            }) {
                tick_at(tick, pipeline, &mut writer, &mut outcome)?;
                recorded.pending.pop_first();
            }
        }
        if topic.starts_with(OUTPUT_PREFIX) {
            // The outputs of an earlier replay: ours replace them.
            continue;
        }
        let id = match copied.get(&m.channel.id) {
            Some(&id) => id,
            None => {
                let c = &m.channel;
                let id = writer.add_raw_topic(RawTopic::copy_of(c))?;
                copied.insert(c.id, id);
                id
            }
        };
        writer.write_raw(id, m.data(), t, m.publish_time)?;
        outcome.messages_out += 1;
        if !inputs.contains(topic) {
            continue;
        }
        outcome
            .input_times
            .entry(topic.to_owned())
            .or_default()
            .push(t);
        if fixed && next_fixed.is_none() {
            next_fixed = Some(t + period_ns);
        }
        let result = if let Some(cloud) = cloud {
            match cloud {
                Ok(cloud) => pipeline
                    .on_cloud(&cloud, t)
                    .map(|()| {
                        fed_cloud_ns = Some(
                            phantom_core::time::ns_from_time(&cloud.header.stamp).unwrap_or(t),
                        );
                    })
                    .map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            }
            .map(|()| {
                if settings.write_grid && pipeline.write_grid_msg(&mut grid_msg).is_ok() {
                    grid_msg.header.frame_id.clone_from(&settings.base_frame);
                    Some(())
                } else {
                    None
                }
            })
        } else if topic == topics.imu {
            match m.decode::<Imu>() {
                Ok(imu) => pipeline.on_imu(&imu, t).map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            }
            .map(|()| None)
        } else {
            match m.decode::<Odometry>() {
                Ok(odom) => {
                    let p = &odom.pose.pose.position;
                    outcome.trajectory.push((t, p.x, p.y));
                    pipeline.on_odom(&odom, t);
                    Ok(None)
                }
                Err(e) => Err(e.to_string()),
            }
        };
        match result {
            Ok(Some(())) => {
                writer.write(&grid_topic, &grid_msg, t, t)?;
                outcome.messages_out += 1;
            }
            Ok(None) => {}
            Err(e) => outcome.input_errors.push((t, topic.to_owned(), e)),
        }
    }
    // Ticks up to the last message read (not past it: after damage there is no input).
    let last = outcome.span_ns.map_or(0, |s| s.1);
    if fixed {
        while let Some(tick) = next_fixed.filter(|&k| k <= last) {
            tick_at(tick, pipeline, &mut writer, &mut outcome)?;
            next_fixed = Some(tick + period_ns);
        }
    } else {
        while let Some(tick) = recorded.pending.pop_first().filter(|&k| k <= last) {
            tick_at(tick, pipeline, &mut writer, &mut outcome)?;
        }
    }
    outcome.damage = damage_text(stream.messages.report(), &bag.display().to_string());
    outcome.unchecked = stream
        .messages
        .report()
        .unread_note()
        .map(|n| format!("{}: {n}", bag.display()))
        .into_iter()
        .collect();
    if let (true, Some(report)) = (outcome.damage.is_empty(), &damage_pass1) {
        outcome.damage = damage_text(report, &bag.display().to_string());
    }
    outcome.recorded_cmds = recorded.cmds;
    outcome.recorded_status = recorded.statuses;
    writer.finish()?;
    outcome.wall_s = started.elapsed().as_secs_f64();
    Ok(outcome)
}

/// Which recorded messages give the tick times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TickSource {
    Status,
    CmdVel,
    Fixed,
}

/// What the bag recorded of the live node: its commands and statuses (for the report) and,
/// from them, the tick times not yet replayed.
struct Recorded<'a> {
    topics: &'a ReplayTopics,
    /// Learn from messages as they are read (off once a first pass has learned them all).
    collecting: bool,
    source: Option<TickSource>,
    cmds: Vec<(u64, [f64; 2])>,
    statuses: Vec<RecordedStatus>,
    /// Tick times not replayed yet, ascending, no duplicates (a recorder may log one twice).
    pending: BTreeSet<u64>,
    /// For a status schedule: the cloud stamp each live tick saw.
    saw_cloud: std::collections::HashMap<u64, Option<u64>>,
}

impl<'a> Recorded<'a> {
    fn new(topics: &'a ReplayTopics) -> Self {
        Self {
            topics,
            collecting: true,
            source: None,
            cmds: Vec::new(),
            statuses: Vec::new(),
            pending: BTreeSet::new(),
            saw_cloud: std::collections::HashMap::new(),
        }
    }

    fn learn(&mut self, m: &phantom_bag::BagMessage) {
        if !self.collecting {
            return;
        }
        if m.topic() == self.topics.recorded_cmd {
            if let Some(c) = twist_of(m) {
                self.cmds.push((m.log_time, c));
                if self.source == Some(TickSource::CmdVel) {
                    self.pending.insert(m.log_time);
                }
            }
        } else if m.topic() == self.topics.recorded_status {
            if let Some(s) = parse_status(m) {
                if self.source == Some(TickSource::Status) {
                    self.pending.insert(s.t_ns);
                    self.saw_cloud.insert(s.t_ns, s.grid_stamp_ns);
                }
                self.statuses.push(s);
            }
        }
    }

    /// Ticks from now on come from `source`, starting with what was learned so far.
    fn schedule_from(&mut self, source: TickSource) {
        self.source = Some(source);
        match source {
            TickSource::Status => {
                for s in &self.statuses {
                    self.pending.insert(s.t_ns);
                    self.saw_cloud.insert(s.t_ns, s.grid_stamp_ns);
                }
            }
            TickSource::CmdVel => self.pending.extend(self.cmds.iter().map(|c| c.0)),
            TickSource::Fixed => {}
        }
    }
}

/// The bag's messages, read `window_ns` ahead of the one handed out, so recorded ticks are
/// learned before the replay reaches their time.
struct Lookahead {
    messages: phantom_bag::Messages,
    buffer: std::collections::VecDeque<phantom_bag::BagMessage>,
    window_ns: u64,
    error: Option<BagError>,
    done: bool,
}

impl Lookahead {
    fn new(messages: phantom_bag::Messages, window_ns: u64) -> Self {
        Self {
            messages,
            buffer: std::collections::VecDeque::new(),
            window_ns,
            error: None,
            done: false,
        }
    }

    fn next(
        &mut self,
        recorded: &mut Recorded<'_>,
    ) -> Option<Result<phantom_bag::BagMessage, BagError>> {
        while !self.done {
            if let (Some(first), Some(last)) = (self.buffer.front(), self.buffer.back()) {
                if last.log_time.saturating_sub(first.log_time) >= self.window_ns {
                    break;
                }
            }
            match self.messages.next() {
                None => self.done = true,
                Some(Ok(m)) => {
                    recorded.learn(&m);
                    self.buffer.push_back(m);
                }
                Some(Err(e)) => {
                    self.error = Some(e);
                    self.done = true;
                }
            }
        }
        match self.buffer.pop_front() {
            Some(m) => Some(Ok(m)),
            None => self.error.take().map(Err),
        }
    }
}
