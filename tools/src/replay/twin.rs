//! `phantom replay BAG --node twin`: a recorded run of the `twin` node through its pipeline
//! ([`TwinPipeline`]) on bag time, its odometry and IMU compared with the recorded ones as raw
//! CDR bytes.
//!
//! The twin's state is integrated from its first tick, so the bag must hold the twin's ticks
//! from its start (record first, then start the twin). Ticks, in order of preference:
//!
//! - **status**: each recorded `/phantom/twin/status` (one per live tick) gives the tick's time
//!   and index and names the command the live twin had by its source timestamp, with the
//!   twin's own receive time; the replay hands the pipeline that command of the bag's
//!   `/cmd_vel`, received then. A tick index of 0 is a twin built anew (configure, or an
//!   activation after it ran): the replay starts a fresh twin there too. A tick whose status
//!   the (best-effort) recorder dropped is replayed at its recorded odometry stamp, with the
//!   next status's command if the twin had received it by then.
//! - **odometry stamps** (a bag without statuses): a tick at each recorded odometry stamp,
//!   each command received at its log time (the recorder's receive time, close to the twin's).
//! - **fixed rate** (`--fixed-rate`): a tick every [`STEP_S`] from the first recorded
//!   odometry stamp, commands at their log times.
//!
//! A replayed odometry (IMU) message is compared with the recorded one of the same stamp;
//! "identical" means the same CDR bytes. The output bag holds the input plus
//! `/phantom/replay/{odom,imu,twin_status}`, logged at the tick times.
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{anyhow, Context as _, Result};
use phantom::ros_args::RosArgs;
use phantom_bag::{
    BagMessage, BagReader, BagWriter, ChunkCompression, Filter, QosProfile, WriterSettings,
};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, RosMessage, StringMsg, Twist};
use phantom_pipelines::twin::{TwinPipeline, TwinStatus, TwinTick, STEP_S};
use serde::Serialize;

use super::engine::{copy_through, damage_text, OUTPUT_PREFIX};
use crate::replay_cmd::ReplayArgs;

/// Topics a twin replay reads.
#[derive(Debug, Clone)]
pub struct TwinTopics {
    /// The commands (Twist).
    pub cmd: String,
    /// The twin's statuses.
    pub status: String,
    /// The recorded odometry.
    pub odom: String,
    /// The recorded IMU.
    pub imu: String,
}

impl Default for TwinTopics {
    fn default() -> Self {
        Self {
            cmd: "/cmd_vel".into(),
            status: phantom::twin_node::STATUS_TOPIC.into(),
            odom: "/dlio/odom_node/odom".into(),
            imu: "/bno055/imu".into(),
        }
    }
}

/// Where the replay's ticks came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TwinSchedule {
    /// The twin's recorded statuses.
    Status,
    /// The recorded odometry stamps.
    OdomStamps,
    /// Every step from the first odometry stamp.
    FixedRate,
}

/// How a replayed topic compares with the recorded one.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Agreement {
    /// Recorded messages.
    pub recorded: usize,
    /// Recorded messages with a replayed one of the same stamp.
    pub paired: usize,
    /// Of those, with the same CDR bytes.
    pub identical: usize,
    /// The stamp of the first pair that differs, ns.
    pub first_difference_ns: Option<u64>,
}

/// What a twin replay gave.
#[derive(Debug, Clone, Serialize)]
pub struct TwinOutcome {
    /// Where the ticks came from.
    pub schedule: TwinSchedule,
    /// Replayed ticks.
    pub ticks: usize,
    /// Odometry against the recorded odometry.
    pub odom: Agreement,
    /// IMU against the recorded IMU.
    pub imu: Agreement,
    /// What the replay had to make up (a command the bag lacks, a tick it missed).
    pub notes: Vec<String>,
    /// Damage met in the bag.
    pub damage: Vec<String>,
    /// Messages read, written.
    pub messages_in: u64,
    /// Messages written.
    pub messages_out: u64,
    /// Bag seconds replayed.
    pub bag_s: f64,
    /// Wall time, s.
    #[serde(skip)]
    pub wall_s: f64,
}

/// The recorded messages the replay rests on and compares with.
#[derive(Default)]
struct Recorded {
    /// Commands: (log time, publish time, command).
    cmds: Vec<(u64, u64, Twist)>,
    statuses: Vec<TwinStatus>,
    unparsed_statuses: usize,
    /// Recorded odometry and IMU payloads by header stamp.
    odom: BTreeMap<u64, Vec<u8>>,
    imu: BTreeMap<u64, Vec<u8>>,
    span_ns: Option<(u64, u64)>,
}

impl Recorded {
    fn read(reader: &BagReader, topics: &TwinTopics) -> Result<(Self, Vec<String>)> {
        for c in reader.channels() {
            let want = if c.topic == topics.cmd {
                Twist::TYPE_NAME
            } else if c.topic == topics.status {
                StringMsg::TYPE_NAME
            } else if c.topic == topics.odom {
                Odometry::TYPE_NAME
            } else if c.topic == topics.imu {
                Imu::TYPE_NAME
            } else {
                continue;
            };
            if c.type_name != want {
                return Err(anyhow!(
                    "topic {} holds {}, but the twin's replay reads {want}",
                    c.topic,
                    c.type_name
                ));
            }
        }
        let names = [&topics.cmd, &topics.status, &topics.odom, &topics.imu];
        let mut msgs = reader.messages_tolerant(Filter::topics(names.map(String::clone)))?;
        let mut r = Self::default();
        for m in msgs.by_ref() {
            r.learn(&m?, topics)?;
        }
        Ok((r, damage_text(msgs.report(), "reading the recorded twin")))
    }

    fn learn(&mut self, m: &BagMessage, topics: &TwinTopics) -> Result<()> {
        let bad = |what: &str| format!("{} at {} ns: not a {what}", m.topic(), m.log_time);
        self.span_ns = Some(self.span_ns.map_or((m.log_time, m.log_time), |(a, b)| {
            (a.min(m.log_time), b.max(m.log_time))
        }));
        if m.topic() == topics.cmd {
            let t: Twist = m.decode().with_context(|| bad("Twist"))?;
            self.cmds.push((m.log_time, m.publish_time, t));
        } else if m.topic() == topics.status {
            let s: StringMsg = m.decode().with_context(|| bad("String"))?;
            match TwinStatus::parse(&s.data) {
                Some(s) => self.statuses.push(s),
                None => self.unparsed_statuses += 1,
            }
        } else if m.topic() == topics.odom {
            let o: Odometry = m.decode().with_context(|| bad("Odometry"))?;
            self.odom
                .entry(o.header.stamp.as_nanos())
                .or_insert_with(|| m.data().to_vec());
        } else if m.topic() == topics.imu {
            let i: Imu = m.decode().with_context(|| bad("Imu"))?;
            self.imu
                .entry(i.header.stamp.as_nanos())
                .or_insert_with(|| m.data().to_vec());
        }
        Ok(())
    }

    /// The command a status names: by its source time, else the latest logged by its receive
    /// time (noted).
    fn command_of(&self, s: &TwinStatus, notes: &mut Vec<String>) -> Option<Twist> {
        let recv_ns = s.cmd_recv_ns?;
        if let Some(src) = s.cmd_source_ns {
            if let Some((_, _, t)) = self.cmds.iter().find(|(_, p, _)| *p == src) {
                return Some(*t);
            }
        }
        notes.push(format!(
            "tick {} at {} ns: its command (source time {:?}) is not in the bag; took the \
             latest logged by {recv_ns} ns",
            s.tick, s.t_ns, s.cmd_source_ns
        ));
        let k = self.cmds.partition_point(|(log, _, _)| *log <= recv_ns);
        k.checked_sub(1).map(|k| self.cmds[k].2)
    }
}

/// Hands `pipeline` the command status `s` names, unless it has it already.
fn take_command(
    r: &Recorded,
    pipeline: &mut TwinPipeline,
    s: &TwinStatus,
    notes: &mut Vec<String>,
) {
    let Some(recv) = s.cmd_recv_ns else { return };
    if pipeline.latest_cmd_times() != Some((recv, s.cmd_source_ns)) {
        if let Some(t) = r.command_of(s, notes) {
            pipeline.on_cmd(&t, recv, s.cmd_source_ns);
        }
    }
}

/// The ticks before status `s` whose statuses the recorder dropped (`expected..s.tick`),
/// replayed at the recorded odometry stamps between the last tick and `s`'s when there are
/// as many: each had `s`'s command if it had been received by then, else the one before.
fn fill_gap(
    r: &Recorded,
    pipeline: &mut TwinPipeline,
    (s, expected): (&TwinStatus, u64),
    ticks: &mut Vec<TwinTick>,
    notes: &mut Vec<String>,
) {
    let after = ticks.last().map_or(0, |t| t.status.t_ns + 1);
    let stamps: Vec<u64> = r.odom.range(after..s.t_ns).map(|(t, _)| *t).collect();
    let missing = s.tick - expected;
    if stamps.len() as u64 != missing {
        notes.push(format!(
            "ticks {expected}..{} are missing from the bag, their odometry too: the replay \
             after them cannot match",
            s.tick
        ));
        return;
    }
    notes.push(format!(
        "ticks {expected}..{} have no status in the bag: replayed at their odometry stamps",
        s.tick
    ));
    for t in stamps {
        if s.cmd_recv_ns.is_some_and(|recv| recv <= t) {
            take_command(r, pipeline, s, notes);
        }
        ticks.push(pipeline.tick(t));
    }
}

/// The replayed ticks by the twin's statuses.
fn ticks_by_status(
    r: &Recorded,
    make: &mut dyn FnMut() -> Result<TwinPipeline>,
    notes: &mut Vec<String>,
) -> Result<Vec<TwinTick>> {
    let first = &r.statuses[0];
    if first.tick != 0 {
        return Err(anyhow!(
            "the bag begins at the twin's tick {} ({} ns): the twin's state before it is not in \
             the bag; record from before the twin starts",
            first.tick,
            first.t_ns
        ));
    }
    let mut pipeline = make()?;
    let mut ticks = Vec::with_capacity(r.statuses.len());
    let mut expected = 0;
    for s in &r.statuses {
        if s.tick == 0 && expected != 0 {
            pipeline = make()?;
        } else if s.tick < expected {
            notes.push(format!("tick {}'s status came again: taken once", s.tick));
            continue;
        } else if s.tick > expected {
            fill_gap(r, &mut pipeline, (s, expected), &mut ticks, notes);
        }
        expected = s.tick + 1;
        take_command(r, &mut pipeline, s, notes);
        ticks.push(pipeline.tick(s.t_ns));
    }
    Ok(ticks)
}

/// The replayed ticks at `times`, each command received at its log time.
fn ticks_at(r: &Recorded, times: &[u64], pipeline: &mut TwinPipeline) -> Vec<TwinTick> {
    let mut next_cmd = 0;
    times
        .iter()
        .map(|&t| {
            while let Some((log, publish, cmd)) = r.cmds.get(next_cmd).filter(|c| c.0 <= t) {
                pipeline.on_cmd(cmd, *log, Some(*publish));
                next_cmd += 1;
            }
            pipeline.tick(t)
        })
        .collect()
}

/// How the replayed messages of `topic` compare with the recorded `payloads` by stamp.
fn agreement<'a>(
    recorded: &BTreeMap<u64, Vec<u8>>,
    replayed: impl Iterator<Item = (u64, &'a [u8])>,
) -> Agreement {
    let mut a = Agreement {
        recorded: recorded.len(),
        ..Agreement::default()
    };
    for (stamp, bytes) in replayed {
        let Some(live) = recorded.get(&stamp) else {
            continue;
        };
        a.paired += 1;
        if live.as_slice() == bytes {
            a.identical += 1;
        } else if a.first_difference_ns.is_none() {
            a.first_difference_ns = Some(stamp);
        }
    }
    a
}

/// A replayed tick's messages, encoded: odometry, IMU, status.
type Encoded = (u64, Vec<u8>, Vec<u8>, StringMsg);

/// Copies `bag` into `out` with the replayed ticks' messages, each logged at its tick time;
/// the messages read and written.
fn write_output(
    reader: &BagReader,
    encoded: &[Encoded],
    out: &Path,
    writer_settings: WriterSettings,
) -> Result<(u64, u64, Vec<String>)> {
    let mut writer = BagWriter::create(out, writer_settings)?;
    let reliable = [QosProfile::reliable()];
    let odom_id = writer.add_topic::<Odometry>(&format!("{OUTPUT_PREFIX}/odom"), &reliable)?;
    let imu_id = writer.add_topic::<Imu>(&format!("{OUTPUT_PREFIX}/imu"), &reliable)?;
    let status_topic = format!("{OUTPUT_PREFIX}/twin_status");
    writer.add_topic::<StringMsg>(&status_topic, &reliable)?;
    let mut copied = BTreeMap::new();
    let (mut messages_in, mut next) = (0u64, 0usize);
    let mut write_until = |writer: &mut BagWriter, until: u64| -> Result<()> {
        while let Some((t, odom, imu, status)) = encoded.get(next).filter(|e| e.0 <= until) {
            writer.write_raw(odom_id, odom, *t, *t)?;
            writer.write_raw(imu_id, imu, *t, *t)?;
            writer.write(&status_topic, status, *t, *t)?;
            next += 1;
        }
        Ok(())
    };
    let mut msgs = reader.messages_tolerant(Filter::all())?;
    for m in msgs.by_ref() {
        let m = m?;
        write_until(&mut writer, m.log_time)?;
        copy_through(&mut writer, &mut copied, &m)?;
        messages_in += 1;
    }
    write_until(&mut writer, u64::MAX)?;
    let damage = damage_text(msgs.report(), "copying the bag");
    let report = writer.finish()?;
    Ok((messages_in, report.message_count, damage))
}

/// Replays `bag` through the twin `make` builds into `out`.
pub fn replay(
    make: &mut dyn FnMut() -> Result<TwinPipeline>,
    bag: &Path,
    out: &Path,
    force_fixed_rate: bool,
    writer_settings: WriterSettings,
) -> Result<TwinOutcome> {
    let started = Instant::now();
    let topics = TwinTopics::default();
    let reader = BagReader::open(bag)?;
    let (recorded, mut damage) = Recorded::read(&reader, &topics)?;
    let mut notes = Vec::new();
    if recorded.unparsed_statuses > 0 {
        notes.push(format!(
            "{} messages on {} are not twin statuses",
            recorded.unparsed_statuses, topics.status
        ));
    }
    let (schedule, ticks) = if !force_fixed_rate && !recorded.statuses.is_empty() {
        let ticks = ticks_by_status(&recorded, make, &mut notes)?;
        (TwinSchedule::Status, ticks)
    } else {
        let stamps: Vec<u64> = recorded.odom.keys().copied().collect();
        let (Some(&first), Some(&last)) = (stamps.first(), stamps.last()) else {
            return Err(anyhow!(
                "{}: no tick times: neither {} nor {} has a message",
                bag.display(),
                topics.status,
                topics.odom
            ));
        };
        let (schedule, times) = if force_fixed_rate {
            let step_ns = (STEP_S * 1e9) as u64;
            let n = (last - first) / step_ns + 1;
            let times = (0..n).map(|k| first + k * step_ns).collect();
            (TwinSchedule::FixedRate, times)
        } else {
            (TwinSchedule::OdomStamps, stamps)
        };
        (schedule, ticks_at(&recorded, &times, &mut make()?))
    };
    let encoded = ticks
        .iter()
        .map(|t| -> Result<Encoded> {
            let status = StringMsg {
                data: t.status.to_json(),
            };
            Ok((t.status.t_ns, t.odom.to_cdr()?, t.imu.to_cdr()?, status))
        })
        .collect::<Result<Vec<_>>>()?;
    let odom = agreement(
        &recorded.odom,
        encoded.iter().map(|e| (e.0, e.1.as_slice())),
    );
    let imu = agreement(&recorded.imu, encoded.iter().map(|e| (e.0, e.2.as_slice())));
    let (messages_in, messages_out, mut copy_damage) =
        write_output(&reader, &encoded, out, writer_settings)?;
    damage.append(&mut copy_damage);
    Ok(TwinOutcome {
        schedule,
        ticks: ticks.len(),
        odom,
        imu,
        notes,
        damage,
        messages_in,
        messages_out,
        bag_s: recorded.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9),
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The replay's summary lines: `bag_s` seconds of bag of `messages_in` messages (and `what`
/// was made of them) replayed in `wall_s` seconds, and the output written.
pub(crate) fn say_replayed((bag_s, wall_s): (f64, f64), messages_in: u64, what: &str, out: &Path) {
    eprintln!(
        "phantom: replayed {bag_s:.2} s of bag ({messages_in} messages, {what}) in {wall_s:.3} \
         s: {:.1}× real time",
        bag_s / wall_s.max(1e-9)
    );
    eprintln!("phantom: wrote {}", out.display());
}

/// Writes `value` as `report.json` in `--report`'s folder, when given.
pub(crate) fn write_report<T: Serialize>(dir: Option<&Path>, value: &T) -> Result<()> {
    let Some(dir) = dir else { return Ok(()) };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(value)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("phantom: report in {}", path.display());
    Ok(())
}

/// `phantom replay BAG --node twin --out OUT`: the twin of `--params` (section `twin:`).
pub fn run(a: &ReplayArgs, ros_args: &RosArgs, out: &Path) -> Result<()> {
    if a.model.is_some() {
        return Err(anyhow!(
            "--model: the twin has no model; its effects are in --params (section twin:)"
        ));
    }
    let p: TwinParams = phantom::params::load("twin", ros_args)?;
    let mut make = || phantom::twin_node::pipeline_of(&p);
    let o = replay(
        &mut make,
        &a.bag,
        out,
        a.fixed_rate,
        output_writer(a.compress),
    )
    .with_context(|| format!("replaying {}", a.bag.display()))?;
    for d in &o.damage {
        eprintln!("phantom: warning: {d}");
    }
    for n in &o.notes {
        eprintln!("phantom: note: {n}");
    }
    let what = format!("{} twin ticks by {:?}", o.ticks, o.schedule);
    say_replayed((o.bag_s, o.wall_s), o.messages_in, &what, out);
    let topics = TwinTopics::default();
    for (topic, ag) in [(&topics.odom, &o.odom), (&topics.imu, &o.imu)] {
        eprintln!(
            "phantom: vs {topic}: {} of {} recorded messages bit-identical ({} with a replayed \
             tick of their stamp){}",
            ag.identical,
            ag.recorded,
            ag.paired,
            ag.first_difference_ns
                .map(|t| format!("; the first differing at {t} ns"))
                .unwrap_or_default()
        );
    }
    write_report(a.report.as_deref(), &o)
}

/// The output bag's layout for `--compress`.
pub(crate) fn output_writer(compress: bool) -> WriterSettings {
    WriterSettings {
        compression: if compress {
            ChunkCompression::Zstd
        } else {
            ChunkCompression::None
        },
        ..WriterSettings::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn make() -> Result<TwinPipeline> {
        Ok(TwinPipeline::new(&TwinParams::default())?)
    }

    /// A live-like run: commands at 10 Hz received a little after they were published, ticks
    /// at 50 Hz with jitter; the bag as the recorder would write it.
    fn live_bag(path: &Path, drop_status: Option<u64>) -> usize {
        let mut w = BagWriter::create(path, WriterSettings::default()).expect("bag");
        let mut twin = make().expect("twin");
        let mut ticks = 0;
        for k in 0..300u64 {
            let t = 1_000_000_000 + k * 20_000_000 + (k * 7919) % 900_000;
            if k % 5 == 2 {
                let cmd = Twist::planar(0.4, 0.3 * ((k / 5) as f64).sin());
                let (sent, recv) = (t - 300_000, t - 200_000);
                twin.on_cmd(&cmd, recv, Some(sent));
                w.write("/cmd_vel", &cmd, recv + 50_000, sent).expect("cmd");
            }
            let tick = twin.tick(t);
            w.write("/dlio/odom_node/odom", &tick.odom, t + 90_000, t)
                .expect("odom");
            w.write("/bno055/imu", &tick.imu, t + 90_000, t)
                .expect("imu");
            let status = StringMsg {
                data: tick.status.to_json(),
            };
            if drop_status != Some(k) {
                w.write(phantom::twin_node::STATUS_TOPIC, &status, t + 95_000, t)
                    .expect("status");
            }
            ticks += 1;
        }
        w.finish().expect("finish");
        ticks
    }

    #[test]
    fn a_status_schedule_replays_every_odometry_and_imu_bit_for_bit() {
        let dir = tempfile::tempdir().expect("dir");
        let bag = dir.path().join("live.mcap");
        let n = live_bag(&bag, None);
        let out = dir.path().join("replay.mcap");
        let o = replay(&mut make, &bag, &out, false, WriterSettings::default()).expect("replay");
        assert_eq!(o.schedule, TwinSchedule::Status);
        assert_eq!((o.odom.recorded, o.odom.identical), (n, n), "{o:?}");
        assert_eq!(o.imu.identical, n);
        assert!(o.notes.is_empty(), "{:?}", o.notes);
        let fixed = replay(&mut make, &bag, &out, true, WriterSettings::default()).expect("fixed");
        assert_eq!(fixed.schedule, TwinSchedule::FixedRate);
        assert!(fixed.odom.identical < n / 10, "{fixed:?}");
    }

    #[test]
    fn a_tick_whose_status_the_recorder_dropped_is_replayed_at_its_odometry_stamp() {
        let dir = tempfile::tempdir().expect("dir");
        let bag = dir.path().join("live.mcap");
        // Tick 102 is the first after the command of tick 102 came (k % 5 == 2).
        let n = live_bag(&bag, Some(102));
        let out = dir.path().join("replay.mcap");
        let o = replay(&mut make, &bag, &out, false, WriterSettings::default()).expect("replay");
        assert_eq!(
            (o.ticks, o.odom.identical, o.imu.identical),
            (n, n, n),
            "{o:?}"
        );
        assert_eq!(
            o.notes,
            ["ticks 102..103 have no status in the bag: replayed at their odometry stamps"]
        );
    }

    #[test]
    fn a_bag_without_the_twins_start_is_refused() {
        let dir = tempfile::tempdir().expect("dir");
        let bag = dir.path().join("late.mcap");
        let mut w = BagWriter::create(&bag, WriterSettings::default()).expect("bag");
        let mut twin = make().expect("twin");
        twin.tick(1);
        let late = StringMsg {
            data: twin.tick(2).status.to_json(),
        };
        w.write(phantom::twin_node::STATUS_TOPIC, &late, 3, 2)
            .expect("status");
        w.finish().expect("finish");
        let e = replay(
            &mut make,
            &bag,
            &dir.path().join("o.mcap"),
            false,
            Default::default(),
        )
        .expect_err("no start");
        assert!(e.to_string().contains("begins at the twin's tick 1"), "{e}");
    }
}
