//! The replay loop: bag in, pipeline ticks on bag time, bag out.
//!
//! Every message is streamed in log-time order and copied raw to the output. Sensor messages
//! wait in a queue per input; each tick is fed the messages it rests on, then run. The live
//! tick times come from the recorded status and command topics (see [`super::schedule`]).
//! A recorded status says what the live tick had (its latest cloud, IMU and odometry, by
//! header stamp, and the IMU that levelled the grid): that tick gets exactly those, each cloud
//! after the IMU sample that levelled it live, and the safety filter is given the node's
//! receive times, so bursty or jittery inputs replay bit for bit. Without that record (a
//! command schedule, a fixed rate, an older recording) a tick gets every input logged at or
//! before its time, received at its log time (the recorder's receive time, the closest thing
//! to the node's). The replay must know each recorded tick a little before its time:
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
    Float32MultiArray, Header, Imu, OccupancyGrid, Odometry, Path as PathMsg, PointCloud2,
    PoseStamped, RosMessage, StringMsg, Time, Twist, TwistStamped,
};

use super::schedule::ScheduleSource;
use phantom::grid_policy_node::diag_layout;
use phantom_pipelines::grid_policy::InputsSeen;
use phantom_pipelines::status::CycleStatus;
use phantom_pipelines::{NodeInput, NodePipeline};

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
    /// Routes (nav_msgs/Path).
    pub path: String,
    /// Single goals (PoseStamped).
    pub goal: String,
    /// The recorded command (Twist or TwistStamped) to compare against.
    pub recorded_cmd: String,
    /// The recorded node's status (JSON with `t_ns`), the preferred tick source.
    pub recorded_status: String,
    /// A person's resume (the field node's `/phantom/resume`).
    pub resume: String,
}

impl Default for ReplayTopics {
    fn default() -> Self {
        Self {
            cloud: "/livox/lidar".into(),
            imu: "/bno055/imu".into(),
            odom: "/dlio/odom_node/odom".into(),
            path: "/phantom/waypoints".into(),
            goal: "/goal_pose".into(),
            recorded_cmd: "/cmd_vel".into(),
            recorded_status: "/phantom/status".into(),
            resume: "/phantom/resume".into(),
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
    /// The field node's mission state after the tick.
    pub field: Option<phantom_core::field_mission::FieldStatus>,
}

/// A recorded live status, for checking the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedStatus {
    /// The live tick time.
    pub t_ns: u64,
    /// The cloud stamp the live policy saw.
    pub grid_stamp_ns: Option<u64>,
    /// The stamp of the IMU sample that levelled that cloud's grid.
    pub grid_imu_stamp_ns: Option<u64>,
    /// The live command.
    pub cmd: Option<[f64; 2]>,
    /// The inputs the live tick rested on, when the node recorded them.
    pub inputs: Option<InputsSeen>,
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

/// The topics a replay of `pipeline` cannot do without: what the node needs, and what its
/// safety filter requires among the inputs it takes.
fn required_topics<'a, P: NodePipeline>(
    s: &'a ReplaySettings,
    pipeline: &P,
) -> Vec<(&'a str, &'static str)> {
    let safety = s.safety.required_inputs.iter().filter_map(|i| {
        let input = match i {
            SafetyInput::Cloud => NodeInput::Cloud,
            SafetyInput::Imu => NodeInput::Imu,
            SafetyInput::Odom => NodeInput::Odom,
        };
        P::INPUTS.contains(&input).then_some(input)
    });
    let mut need = Vec::new();
    for input in pipeline.needs().iter().copied().chain(safety) {
        let t = Slot::of_input(input).topic(&s.topics);
        if !need.contains(&t) {
            need.push(t);
        }
    }
    need
}

pub(crate) fn damage_text(r: &phantom_bag::ReadReport, what: &str) -> Vec<String> {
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
    let s = CycleStatus::parse(&m.decode::<StringMsg>().ok()?.data)?;
    Some(RecordedStatus {
        t_ns: s.t_ns,
        grid_stamp_ns: s.grid_stamp_ns,
        grid_imu_stamp_ns: s.grid_imu_stamp_ns,
        cmd: Some(s.cmd),
        inputs: s.inputs,
    })
}

impl ReplayOutcome {
    /// Nothing replayed yet, the ticks to come from `schedule`.
    fn empty(schedule: ScheduleSource) -> Self {
        Self {
            ticks: Vec::new(),
            compute_ns: Vec::new(),
            recorded_cmds: Vec::new(),
            recorded_status: Vec::new(),
            input_times: BTreeMap::new(),
            trajectory: Vec::new(),
            input_errors: Vec::new(),
            tick_errors: Vec::new(),
            schedule,
            messages_in: 0,
            messages_out: 0,
            span_ns: None,
            damage: Vec::new(),
            unchecked: Vec::new(),
            wall_s: 0.0,
        }
    }
}

/// The topics `required`, each in `types` (the bag's topics) with its type.
fn check_topics(
    types: &BTreeMap<String, String>,
    required: &[(&str, &'static str)],
    settings: &ReplaySettings,
    bag: &Path,
) -> Result<(), ReplayError> {
    for &(topic, type_name) in required {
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
}

/// A finished bag's statistics: the messages on the recorded status and command topics
/// (which of them gives the tick times is then known in one pass); `None` without a summary.
fn recorded_counts(reader: &BagReader, topics: &ReplayTopics) -> Option<(u64, u64)> {
    reader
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
        })
}

/// The replay's output topics in `writer`: command, grid, diagnostics and status.
fn add_output_topics(
    writer: &mut BagWriter,
    stamped_cmd_vel: bool,
) -> Result<[String; 4], ReplayError> {
    let reliable = [QosProfile::reliable()];
    let cmd_topic = format!("{OUTPUT_PREFIX}/cmd_vel");
    let grid_topic = format!("{OUTPUT_PREFIX}/grid");
    let diag_topic = format!("{OUTPUT_PREFIX}/diagnostics");
    let status_topic = format!("{OUTPUT_PREFIX}/status");
    if stamped_cmd_vel {
        writer.add_topic::<TwistStamped>(&cmd_topic, &reliable)?;
    } else {
        writer.add_topic::<Twist>(&cmd_topic, &reliable)?;
    }
    writer.add_topic::<OccupancyGrid>(&grid_topic, &reliable)?;
    writer.add_topic::<Float32MultiArray>(&diag_topic, &reliable)?;
    writer.add_topic::<StringMsg>(&status_topic, &reliable)?;
    Ok([cmd_topic, grid_topic, diag_topic, status_topic])
}

/// A bag without a summary: its recorded commands and statuses read to the end into
/// `recorded` (the tick times), the topics checked once their channels are known; the tick
/// source, and the damage this pass met.
fn first_pass(
    reader: &BagReader,
    recorded: &mut Recorded<'_>,
    types: &mut BTreeMap<String, String>,
    required: &[(&str, &'static str)],
    settings: &ReplaySettings,
    bag: &Path,
) -> Result<(TickSource, Option<phantom_bag::ReadReport>), ReplayError> {
    let topics = &settings.topics;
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
    check_topics(types, required, settings, bag)?;
    let damage = (!pass1.report().is_clean()).then(|| pass1.report().clone());
    let source = TickSource::choose(
        settings.force_fixed_rate,
        !recorded.statuses.is_empty(),
        !recorded.cmds.is_empty(),
    );
    recorded.collecting = false;
    Ok((source, damage))
}

/// `m` written unchanged to `writer`, its topic added as the bag had it on first use.
pub(crate) fn copy_through(
    writer: &mut BagWriter,
    copied: &mut BTreeMap<u16, phantom_bag::TopicId>,
    m: &phantom_bag::BagMessage,
) -> Result<(), ReplayError> {
    let id = match copied.get(&m.channel.id) {
        Some(&id) => id,
        None => {
            let c = &m.channel;
            let id = writer.add_raw_topic(RawTopic::copy_of(c))?;
            copied.insert(c.id, id);
            id
        }
    };
    writer.write_raw(id, m.data(), m.log_time, m.publish_time)?;
    Ok(())
}

/// The fixed-rate ticks from `next` up to, not at, `before` into `pending`; `next` is left at
/// the first one not queued.
fn queue_fixed_ticks(
    pending: &mut BTreeSet<u64>,
    next: &mut Option<u64>,
    period_ns: u64,
    before: u64,
) {
    while let Some(tick) = next.filter(|&k| k < before) {
        pending.insert(tick);
        *next = Some(tick + period_ns);
    }
}

/// Replays `bag` through `pipeline` into `out`.
pub fn replay<P: NodePipeline>(
    pipeline: &mut P,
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
    let started = Instant::now();
    let required = required_topics(settings, pipeline);
    let takes: Vec<Slot> = P::INPUTS.iter().map(|&i| Slot::of_input(i)).collect();
    // With a summary the topics are known now: fail before reading anything.
    if reader.mcap_summary().is_some() {
        check_topics(&types, &required, settings, bag)?;
    }
    let period_ns = (1e9 / f64::from(pipeline.control_rate_hz())).round() as u64;
    let mut recorded = Recorded::new(topics);
    // A finished bag's statistics say which recorded topics hold messages: one pass.
    let (source, window_ns, damage_pass1) = match recorded_counts(&reader, topics) {
        Some((statuses, cmds)) => {
            let f = settings.force_fixed_rate;
            (
                TickSource::choose(f, statuses > 0, cmds > 0),
                LOOKAHEAD_NS,
                None,
            )
        }
        // No summary: read the recorded topics to the end first.
        None => {
            let (source, damage) =
                first_pass(&reader, &mut recorded, &mut types, &required, settings, bag)?;
            (source, 0, damage)
        }
    };
    recorded.schedule_from(source);

    let mut writer = BagWriter::create(out, settings.writer.clone())?;
    let [cmd_topic, grid_topic, diag_topic, status_topic] =
        add_output_topics(&mut writer, settings.stamped_cmd_vel)?;

    let mut outcome = ReplayOutcome::empty(source.schedule(topics, period_ns));
    let fixed = source == TickSource::Fixed;
    let mut next_fixed: Option<u64> = None;

    let layout = diag_layout(pipeline.latent().len());
    let mut copied: BTreeMap<u16, phantom_bag::TopicId> = BTreeMap::new();
    let mut feeder = Feeder::default();
    let mut ctx = TickContext {
        settings,
        layout,
        cmd_topic,
        grid_topic,
        diag_topic,
        status_topic,
        grid_msg: OccupancyGrid::default(),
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
        let topic = m.topic();
        if topic.starts_with(OUTPUT_PREFIX) {
            // The outputs of an earlier replay: ours replace them.
            continue;
        }
        copy_through(&mut writer, &mut copied, &m)?;
        outcome.messages_out += 1;
        if topic == topics.resume {
            feeder.resumes.push_back(t);
        }
        if let Some(k) = Slot::of(topic, topics).filter(|k| takes.contains(k)) {
            if fixed && next_fixed.is_none() {
                next_fixed = Some(t + period_ns);
            }
            feeder.queue(&m, k, &mut outcome);
        }
        if fixed {
            queue_fixed_ticks(&mut recorded.pending, &mut next_fixed, period_ns, t);
        }
        feeder.read_to(t);
        run_ready(
            &mut recorded,
            &mut feeder,
            pipeline,
            &mut writer,
            &mut outcome,
            &mut ctx,
            None,
        )?;
    }
    // Ticks up to the last message read (not past it: after damage there is no input).
    let last = outcome.span_ns.map_or(0, |s| s.1);
    if fixed {
        let before = last.saturating_add(1);
        queue_fixed_ticks(&mut recorded.pending, &mut next_fixed, period_ns, before);
    }
    run_ready(
        &mut recorded,
        &mut feeder,
        pipeline,
        &mut writer,
        &mut outcome,
        &mut ctx,
        Some(last),
    )?;
    let read = stream.messages.report();
    let what = bag.display().to_string();
    outcome.damage = damage_text(read, &what);
    if let (true, Some(report)) = (outcome.damage.is_empty(), &damage_pass1) {
        outcome.damage = damage_text(report, &what);
    }
    outcome.unchecked = read
        .unread_note()
        .map(|n| format!("{what}: {n}"))
        .into_iter()
        .collect();
    outcome.recorded_cmds = recorded.cmds;
    outcome.recorded_status = recorded.statuses;
    writer.finish()?;
    outcome.wall_s = started.elapsed().as_secs_f64();
    Ok(outcome)
}

/// What every replayed tick writes with: the output topics and the diagnostics layout.
struct TickContext<'a> {
    settings: &'a ReplaySettings,
    layout: phantom_msgs::MultiArrayLayout,
    cmd_topic: String,
    grid_topic: String,
    diag_topic: String,
    status_topic: String,
    grid_msg: OccupancyGrid,
}

/// Runs, in order, every pending tick whose inputs have all been read. `end` is set once the
/// bag is read to its end (or its damage): then every tick up to `end` runs on what there is.
fn run_ready<P: NodePipeline>(
    recorded: &mut Recorded<'_>,
    feeder: &mut Feeder,
    pipeline: &mut P,
    writer: &mut BagWriter,
    outcome: &mut ReplayOutcome,
    ctx: &mut TickContext<'_>,
    end: Option<u64>,
) -> Result<(), ReplayError> {
    while let Some(&tick) = recorded.pending.first() {
        let status = recorded.status_at.get(&tick);
        let targets = Targets::of(tick, status);
        match end {
            Some(last) if tick > last => break,
            Some(_) => {}
            None if !feeder.has_read(&targets, tick) => break,
            None => {}
        }
        recorded.pending.pop_first();
        feeder.feed_for(&targets, recorded, pipeline, writer, outcome, ctx)?;
        if let Some(inputs) = status.and_then(|s| s.inputs.as_ref()) {
            pipeline.restore_receive_times(inputs);
        }
        // A resume is taken before the tick after it, as the live node takes it.
        while let Some(r) = feeder.resumes.front().copied().filter(|r| *r < tick) {
            feeder.resumes.pop_front();
            pipeline.resume_at(r);
        }
        tick_at(tick, pipeline, writer, outcome, ctx)?;
    }
    if recorded.pending.is_empty() {
        // No tick waits: inputs this far behind the reading can be fed in log-time order.
        feeder.feed_stale(pipeline, writer, outcome, ctx)?;
    }
    Ok(())
}

fn tick_at<P: NodePipeline>(
    t_ns: u64,
    pipeline: &mut P,
    writer: &mut BagWriter,
    outcome: &mut ReplayOutcome,
    ctx: &TickContext<'_>,
) -> Result<(), ReplayError> {
    let settings = ctx.settings;
    let t0 = Instant::now();
    let tick = pipeline.node_tick(t_ns);
    let (cycle, error, status) = (tick.cycle, tick.error, tick.status);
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
        writer.write(&ctx.cmd_topic, &TwistStamped { header, twist }, t_ns, t_ns)?;
    } else {
        writer.write(&ctx.cmd_topic, &twist, t_ns, t_ns)?;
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
        layout: ctx.layout.clone(),
        data,
    };
    writer.write(&ctx.diag_topic, &diag, t_ns, t_ns)?;
    writer.write(
        &ctx.status_topic,
        &StringMsg {
            data: status.to_json(),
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
        field: status.field.clone(),
    });
    Ok(())
}

/// The pipelines' inputs, as queue slots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Cloud = 0,
    Imu = 1,
    Odom = 2,
    Path = 3,
    Goal = 4,
}

/// How many slots there are.
const SLOTS: usize = 5;

impl Slot {
    const ALL: [Self; SLOTS] = [Self::Cloud, Self::Imu, Self::Odom, Self::Path, Self::Goal];

    fn of(topic: &str, topics: &ReplayTopics) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.topic(topics).0 == topic)
    }

    fn of_input(input: NodeInput) -> Self {
        match input {
            NodeInput::Cloud => Self::Cloud,
            NodeInput::Imu => Self::Imu,
            NodeInput::Odom => Self::Odom,
            NodeInput::Path => Self::Path,
            NodeInput::Goal => Self::Goal,
        }
    }

    /// The slot's topic and message type.
    fn topic(self, topics: &ReplayTopics) -> (&str, &'static str) {
        match self {
            Self::Cloud => (&topics.cloud, PointCloud2::TYPE_NAME),
            Self::Imu => (&topics.imu, Imu::TYPE_NAME),
            Self::Odom => (&topics.odom, Odometry::TYPE_NAME),
            Self::Path => (&topics.path, PathMsg::TYPE_NAME),
            Self::Goal => (&topics.goal, PoseStamped::TYPE_NAME),
        }
    }
}

/// Up to which message of one input a tick's pipeline must have been fed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    /// Through the message with this header stamp (what the live node had taken).
    Stamp(u64),
    /// Through the n-th message of the input (routes, which often carry no stamp).
    Count(u64),
    /// Through every message logged at or before this time (no record of what the node had).
    LogTime(u64),
    /// None of them (the live node had taken none yet).
    Nothing,
}

/// A tick's target per input.
#[derive(Debug, Clone, Copy)]
struct Targets([Target; SLOTS]);

impl Targets {
    /// From the tick's recorded status: the stamps (and route counts) its decision rested on
    /// when the node wrote them, else the grid's cloud stamp, else log time.
    fn of(tick: u64, status: Option<&RecordedStatus>) -> Self {
        let mut t = [Target::LogTime(tick); SLOTS];
        let Some(s) = status else { return Self(t) };
        match &s.inputs {
            Some(inputs) => {
                for (slot, input) in Slot::ALL.iter().zip(SafetyInput::ALL) {
                    t[*slot as usize] = match inputs.get(input) {
                        None => Target::Nothing,
                        Some(seen) => {
                            usable(seen.stamp_ns).map_or(Target::LogTime(tick), Target::Stamp)
                        }
                    };
                }
                if let Some(r) = inputs.routes {
                    t[Slot::Path as usize] = Target::Count(r.paths);
                    t[Slot::Goal as usize] = Target::Count(r.goals);
                }
            }
            None => {
                if let Some(g) = s.grid_stamp_ns {
                    t[Slot::Cloud as usize] = Target::Stamp(g);
                }
            }
        }
        Self(t)
    }
}

/// A stamp that identifies a message (zero is what a driver writes that sets none).
fn usable(stamp: Option<u64>) -> Option<u64> {
    stamp.filter(|&s| s > 0)
}

/// One input read from the bag, decoded, not yet fed.
struct Queued {
    log_time: u64,
    stamp_ns: Option<u64>,
    /// Its place among its input's messages (1 for the first).
    seq: u64,
    input: QueuedInput,
}

// The queues hold a few seconds of inputs (the lookahead): boxing the larger messages would
// add an allocation per message and save little.
#[allow(clippy::large_enum_variant)]
enum QueuedInput {
    Cloud(Result<PointCloud2, String>),
    Imu(Result<Imu, String>),
    Odom(Result<Odometry, String>),
    Path(Result<PathMsg, String>),
    Goal(Result<PoseStamped, String>),
}

impl Queued {
    fn decode(m: &phantom_bag::BagMessage, slot: Slot, seq: u64) -> Self {
        fn stamped<M: RosMessage>(
            m: &phantom_bag::BagMessage,
            header: fn(&M) -> &Header,
            wrap: fn(Result<M, String>) -> QueuedInput,
        ) -> (Option<u64>, QueuedInput) {
            let c = m.decode::<M>().map_err(|e| e.to_string());
            let stamp = c
                .as_ref()
                .ok()
                .and_then(|c| usable(phantom_core::time::ns_from_time(&header(c).stamp)));
            (stamp, wrap(c))
        }
        let (stamp_ns, input) = match slot {
            Slot::Cloud => stamped(m, |c: &PointCloud2| &c.header, QueuedInput::Cloud),
            Slot::Imu => stamped(m, |c: &Imu| &c.header, QueuedInput::Imu),
            Slot::Odom => stamped(m, |c: &Odometry| &c.header, QueuedInput::Odom),
            Slot::Path => stamped(m, |c: &PathMsg| &c.header, QueuedInput::Path),
            Slot::Goal => stamped(m, |c: &PoseStamped| &c.header, QueuedInput::Goal),
        };
        Self {
            log_time: m.log_time,
            stamp_ns,
            seq,
            input,
        }
    }

    /// Whether a tick with `target` must have been fed this message.
    fn wanted_by(&self, target: Target) -> bool {
        match target {
            Target::Stamp(s) => self.stamp_ns.map_or(self.log_time <= s, |m| m <= s),
            Target::Count(n) => self.seq <= n,
            Target::LogTime(t) => self.log_time <= t,
            Target::Nothing => false,
        }
    }
}

/// The inputs read but not yet fed, per input, in bag order; fed to the pipeline when a
/// tick needs them, so each tick sees what the live node had, not what the recorder had.
#[derive(Default)]
struct Feeder {
    queues: [std::collections::VecDeque<Queued>; SLOTS],
    /// Highest stamp read per input.
    read_stamp: [Option<u64>; SLOTS],
    /// Messages read per input.
    read_count: [u64; SLOTS],
    /// Log time of the latest message read (any topic).
    read_ns: u64,
    /// Log times of the resumes read and not yet applied.
    resumes: std::collections::VecDeque<u64>,
}

impl Feeder {
    fn push(&mut self, slot: Slot, q: Queued) {
        let i = slot as usize;
        if let Some(s) = q.stamp_ns {
            self.read_stamp[i] = Some(self.read_stamp[i].map_or(s, |o| o.max(s)));
        }
        self.read_count[i] = self.read_count[i].max(q.seq);
        self.queues[i].push_back(q);
    }

    /// Decodes `m`, an input of `slot`, into its queue, noting its time (and an odometry's
    /// position) in `outcome`.
    fn queue(&mut self, m: &phantom_bag::BagMessage, slot: Slot, outcome: &mut ReplayOutcome) {
        let t = m.log_time;
        let times = outcome.input_times.entry(m.topic().to_owned()).or_default();
        times.push(t);
        let queued = Queued::decode(m, slot, self.read_count[slot as usize] + 1);
        if let QueuedInput::Odom(Ok(odom)) = &queued.input {
            let p = &odom.pose.pose.position;
            outcome.trajectory.push((t, p.x, p.y));
        }
        self.push(slot, queued);
    }

    fn read_to(&mut self, log_time: u64) {
        self.read_ns = self.read_ns.max(log_time);
    }

    /// Whether every input `targets` asks for has been read (or waiting is over: the reading
    /// is [`LOOKAHEAD_NS`] past the tick, so a message the recorder missed cannot stall it).
    fn has_read(&self, targets: &Targets, tick: u64) -> bool {
        if self.read_ns > tick.saturating_add(LOOKAHEAD_NS) {
            return true;
        }
        targets.0.iter().enumerate().all(|(i, t)| match *t {
            Target::Stamp(s) => self.read_stamp[i].is_some_and(|r| r >= s),
            Target::Count(n) => self.read_count[i] >= n,
            Target::LogTime(t) => self.read_ns > t,
            Target::Nothing => true,
        })
    }

    /// Feeds what a tick with `targets` rests on: each cloud after the IMU sample that
    /// levelled it live, then the rest of the IMU, the odometry and the routes (the order the
    /// live nodes take a cycle's messages in).
    fn feed_for<P: NodePipeline>(
        &mut self,
        targets: &Targets,
        recorded: &Recorded<'_>,
        pipeline: &mut P,
        writer: &mut BagWriter,
        outcome: &mut ReplayOutcome,
        ctx: &mut TickContext<'_>,
    ) -> Result<(), ReplayError> {
        let [cloud, imu, odom, path, goal] = targets.0;
        while self.queues[Slot::Cloud as usize]
            .front()
            .is_some_and(|q| q.wanted_by(cloud))
        {
            let Some(q) = self.queues[Slot::Cloud as usize].pop_front() else {
                break;
            };
            let levelled_by = q
                .stamp_ns
                .and_then(|s| recorded.levelled_by.get(&s).copied())
                .map_or(Target::LogTime(q.log_time), Target::Stamp);
            self.feed_up_to(Slot::Imu, levelled_by, pipeline, writer, outcome, ctx)?;
            feed_one(q, pipeline, writer, outcome, ctx)?;
        }
        self.feed_up_to(Slot::Imu, imu, pipeline, writer, outcome, ctx)?;
        self.feed_up_to(Slot::Odom, odom, pipeline, writer, outcome, ctx)?;
        self.feed_up_to(Slot::Path, path, pipeline, writer, outcome, ctx)?;
        self.feed_up_to(Slot::Goal, goal, pipeline, writer, outcome, ctx)
    }

    fn feed_up_to<P: NodePipeline>(
        &mut self,
        slot: Slot,
        target: Target,
        pipeline: &mut P,
        writer: &mut BagWriter,
        outcome: &mut ReplayOutcome,
        ctx: &mut TickContext<'_>,
    ) -> Result<(), ReplayError> {
        let queue = &mut self.queues[slot as usize];
        while queue.front().is_some_and(|q| q.wanted_by(target)) {
            if let Some(q) = queue.pop_front() {
                feed_one(q, pipeline, writer, outcome, ctx)?;
            }
        }
        Ok(())
    }

    /// Feeds, in log-time order, the inputs read more than twice [`LOOKAHEAD_NS`] ago: no
    /// tick can still want them unfed, and the queues stay small when no node was recorded.
    fn feed_stale<P: NodePipeline>(
        &mut self,
        pipeline: &mut P,
        writer: &mut BagWriter,
        outcome: &mut ReplayOutcome,
        ctx: &mut TickContext<'_>,
    ) -> Result<(), ReplayError> {
        let limit = self.read_ns.saturating_sub(2 * LOOKAHEAD_NS);
        loop {
            let oldest = (0..SLOTS)
                .filter_map(|i| self.queues[i].front().map(|q| (q.log_time, i)))
                .filter(|(t, _)| *t < limit)
                .min();
            let Some((_, i)) = oldest else { return Ok(()) };
            if let Some(q) = self.queues[i].pop_front() {
                feed_one(q, pipeline, writer, outcome, ctx)?;
            }
        }
    }
}

/// Feeds one input to the pipeline (received at its log time; a tick restores the live
/// receive times when the recording has them) and writes the grid a cloud built.
fn feed_one<P: NodePipeline>(
    q: Queued,
    pipeline: &mut P,
    writer: &mut BagWriter,
    outcome: &mut ReplayOutcome,
    ctx: &mut TickContext<'_>,
) -> Result<(), ReplayError> {
    let t = q.log_time;
    let settings = ctx.settings;
    let topics = &settings.topics;
    let (topic, result) = match q.input {
        QueuedInput::Cloud(cloud) => {
            let r = cloud.and_then(|c| pipeline.on_cloud(&c, t).map_err(|e| e.to_string()));
            if r.is_ok()
                && settings.write_grid
                && pipeline.write_grid_msg(&mut ctx.grid_msg).is_ok()
            {
                ctx.grid_msg
                    .header
                    .frame_id
                    .clone_from(&settings.base_frame);
                writer.write(&ctx.grid_topic, &ctx.grid_msg, t, t)?;
                outcome.messages_out += 1;
            }
            (&topics.cloud, r)
        }
        QueuedInput::Imu(imu) => (
            &topics.imu,
            imu.and_then(|m| pipeline.on_imu(&m, t).map_err(|e| e.to_string())),
        ),
        QueuedInput::Odom(odom) => (&topics.odom, odom.map(|m| pipeline.on_odom(&m, t))),
        QueuedInput::Path(path) => (
            &topics.path,
            path.and_then(|m| pipeline.on_path(&m, t).map_err(|e| e.to_string())),
        ),
        QueuedInput::Goal(goal) => (
            &topics.goal,
            goal.and_then(|m| pipeline.on_goal(&m, t).map_err(|e| e.to_string())),
        ),
    };
    if let Err(e) = result {
        outcome.input_errors.push((t, topic.clone(), e));
    }
    Ok(())
}

/// Which recorded messages give the tick times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TickSource {
    Status,
    CmdVel,
    Fixed,
}

impl TickSource {
    /// The recorded statuses' times when there are any, else the commands', else a fixed rate
    /// (always with `force_fixed`).
    fn choose(force_fixed: bool, statuses: bool, cmds: bool) -> Self {
        if force_fixed {
            Self::Fixed
        } else if statuses {
            Self::Status
        } else if cmds {
            Self::CmdVel
        } else {
            Self::Fixed
        }
    }

    /// The report's name for this source: the topic the ticks come from, or the period.
    fn schedule(self, topics: &ReplayTopics, period_ns: u64) -> ScheduleSource {
        match self {
            Self::Status => ScheduleSource::RecordedStatus {
                topic: topics.recorded_status.clone(),
            },
            Self::CmdVel => ScheduleSource::RecordedCmdVel {
                topic: topics.recorded_cmd.clone(),
            },
            Self::Fixed => ScheduleSource::FixedRate { period_ns },
        }
    }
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
    /// For a status schedule: each live tick's status.
    status_at: std::collections::HashMap<u64, RecordedStatus>,
    /// Cloud stamp → stamp of the IMU sample that levelled its grid live.
    levelled_by: std::collections::HashMap<u64, u64>,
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
            status_at: std::collections::HashMap::new(),
            levelled_by: std::collections::HashMap::new(),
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
                    self.schedule(&s);
                }
                self.statuses.push(s);
            }
        }
    }

    fn schedule(&mut self, s: &RecordedStatus) {
        self.pending.insert(s.t_ns);
        if let (Some(cloud), Some(imu)) = (s.grid_stamp_ns, usable(s.grid_imu_stamp_ns)) {
            self.levelled_by.insert(cloud, imu);
        }
        self.status_at.insert(s.t_ns, s.clone());
    }

    /// Ticks from now on come from `source`, starting with what was learned so far.
    fn schedule_from(&mut self, source: TickSource) {
        self.source = Some(source);
        match source {
            TickSource::Status => {
                for s in std::mem::take(&mut self.statuses) {
                    self.schedule(&s);
                    self.statuses.push(s);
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
