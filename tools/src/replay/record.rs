//! `phantom replay BAG --node record`: the recorder's pipeline ([`RecordPipeline`]) run on a
//! bag of its inputs, writing the bag the recorder would write from them.
//!
//! A recorder's input is each sample it receives: the topic, the payload, the receive time
//! (its clock) and the publisher's source timestamp. Its own bag holds exactly those: the
//! payload, the log time (receive time) and the publish time (source timestamp), in the order
//! it took them. So the replay reads `BAG` in file order, hands each message of a recorded
//! topic to the pipeline as a sample received at its log time and published at its publish
//! time, and writes what the pipeline returns on channels made as the recorder makes them
//! (from the `record` parameters, not copied). Messages of topics the parameters do not name
//! are not recorded (counted).
//!
//! "The same bag" is then checked against `BAG`: the same channels (topic, type, schema,
//! encodings, metadata with the offered QoS) and the same messages in file order (topic,
//! sequence number, log time, publish time and payload bytes). A channel is written with its
//! first message, so a recorded topic that received nothing is in neither bag; the rosbag2
//! metadata record (which names the file) is not compared. Splitting is not replayed: the
//! output is one file, and the comparison needs `BAG` to be one file of a recording.
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{anyhow, Context as _, Result};
use phantom::record_node::{recorded_topic, RecordParams};
use phantom::ros_args::RosArgs;
use phantom_bag::{BagMessage, BagReader, BagWriter, Filter, ReadMode, WriterSettings};
use phantom_pipelines::record::RecordPipeline;
use serde::Serialize;

use super::engine::damage_text;
use crate::replay_cmd::ReplayArgs;

/// How two bags compare, channel by channel and message by message.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct BagComparison {
    /// Channels in the first bag and in the second.
    pub channels: [usize; 2],
    /// Channels (by topic) that differ or are in one bag only.
    pub channel_differences: Vec<String>,
    /// Messages in the first bag and in the second.
    pub messages: [usize; 2],
    /// Messages equal at the same position (topic, sequence, times, payload).
    pub identical: usize,
    /// The first position where they differ, as a sentence.
    pub first_difference: Option<String>,
}

impl BagComparison {
    /// Whether the bags hold the same channels and messages.
    pub fn same(&self) -> bool {
        self.channel_differences.is_empty()
            && self.messages[0] == self.messages[1]
            && self.identical == self.messages[0]
    }
}

/// A message as compared: topic, sequence, log time, publish time.
fn key(m: &BagMessage) -> (&str, u32, u64, u64) {
    (m.topic(), m.sequence, m.log_time, m.publish_time)
}

/// A bag's channels by topic, without their ids, and its messages in file order.
fn read_all(path: &Path) -> Result<(BTreeMap<String, String>, Vec<BagMessage>)> {
    let reader = BagReader::open(path)?;
    let messages = reader
        .scan(Filter::all(), ReadMode::Strict)?
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("reading {}", path.display()))?;
    let channels = reader
        .channels()
        .map(|c| {
            let description = format!(
                "{} {} {:?} {} {:?}",
                c.type_name,
                c.schema_encoding,
                String::from_utf8_lossy(&c.schema_data),
                c.message_encoding,
                c.metadata
            );
            (c.topic.clone(), description)
        })
        .collect();
    Ok((channels, messages))
}

/// Compares bag `a` with bag `b` (module docs: what "the same" means).
pub fn compare_bags(a: &Path, b: &Path) -> Result<BagComparison> {
    let (ca, ma) = read_all(a)?;
    let (cb, mb) = read_all(b)?;
    let mut c = BagComparison {
        channels: [ca.len(), cb.len()],
        messages: [ma.len(), mb.len()],
        ..BagComparison::default()
    };
    for topic in ca.keys().chain(cb.keys().filter(|t| !ca.contains_key(*t))) {
        match (ca.get(topic), cb.get(topic)) {
            (Some(x), Some(y)) if x == y => {}
            (Some(_), Some(_)) => c.channel_differences.push(format!("{topic}: differs")),
            (Some(_), None) => c
                .channel_differences
                .push(format!("{topic}: only in the first")),
            _ => c
                .channel_differences
                .push(format!("{topic}: only in the second")),
        }
    }
    for (i, (x, y)) in ma.iter().zip(&mb).enumerate() {
        if key(x) == key(y) && x.data() == y.data() {
            c.identical += 1;
        } else if c.first_difference.is_none() {
            c.first_difference = Some(format!(
                "message {i}: {:?} ({} bytes) vs {:?} ({} bytes)",
                key(x),
                x.data().len(),
                key(y),
                y.data().len()
            ));
        }
    }
    if c.first_difference.is_none() && ma.len() != mb.len() {
        c.first_difference = Some(format!(
            "message {}: one bag ends there",
            ma.len().min(mb.len())
        ));
    }
    Ok(c)
}

/// What a recorder replay gave.
#[derive(Debug, Clone, Serialize)]
pub struct RecordOutcome {
    /// Messages read.
    pub messages_in: u64,
    /// Messages the pipeline recorded.
    pub recorded: u64,
    /// Messages of topics the parameters do not name, by topic.
    pub not_recorded: BTreeMap<String, u64>,
    /// Messages the pipeline refused (undecodable), as sentences.
    pub refused: Vec<String>,
    /// Damage met in the input bag.
    pub damage: Vec<String>,
    /// The written bag against the input.
    pub comparison: BagComparison,
    /// Bag seconds replayed.
    pub bag_s: f64,
    /// Wall time, s.
    #[serde(skip)]
    pub wall_s: f64,
}

/// Replays `bag` through a recorder with parameters `p` into `out` and compares `out` with
/// `bag`.
pub fn replay(p: &RecordParams, bag: &Path, out: &Path) -> Result<RecordOutcome> {
    let started = Instant::now();
    let mut pipeline = RecordPipeline::new(&p.topics)?;
    let reader = BagReader::open(bag)?;
    // The recorder decodes a topic as the type its parameters give: another type in the bag
    // is a wrong parameter file, said once rather than once per message.
    for c in reader.channels() {
        match pipeline.topics().get(&c.topic) {
            Some(t) if *t != c.type_name => {
                return Err(anyhow!(
                    "{}: topic {} holds {}, but the record parameters record it as {t}",
                    bag.display(),
                    c.topic,
                    c.type_name
                ))
            }
            _ => {}
        }
    }
    let mut writer = BagWriter::create(out, WriterSettings::default())?;
    let mut ids = BTreeMap::new();
    for (topic, type_name) in pipeline.topics() {
        ids.insert(
            topic.clone(),
            writer.add_raw_topic(recorded_topic(topic, type_name)?)?,
        );
    }
    let mut o = RecordOutcome {
        messages_in: 0,
        recorded: 0,
        not_recorded: BTreeMap::new(),
        refused: Vec::new(),
        damage: Vec::new(),
        comparison: BagComparison::default(),
        bag_s: 0.0,
        wall_s: 0.0,
    };
    let mut span: Option<(u64, u64)> = None;
    let mut msgs = reader.scan(Filter::all(), ReadMode::Tolerant)?;
    for m in msgs.by_ref() {
        let m = m?;
        o.messages_in += 1;
        span = Some(span.map_or((m.log_time, m.log_time), |(a, b)| {
            (a.min(m.log_time), b.max(m.log_time))
        }));
        match pipeline.take_cdr(m.topic(), m.data(), m.log_time, Some(m.publish_time)) {
            None => *o.not_recorded.entry(m.topic().to_owned()).or_default() += 1,
            Some(Err(e)) => o.refused.push(format!("at {} ns: {e}", m.log_time)),
            Some(Ok(e)) => {
                writer.write_raw(ids[m.topic()], &e.cdr, e.log_ns, e.publish_ns)?;
                o.recorded += 1;
            }
        }
    }
    o.damage = damage_text(msgs.report(), "reading the recording");
    writer.finish()?;
    o.comparison = compare_bags(bag, out)?;
    o.bag_s = span.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
    o.wall_s = started.elapsed().as_secs_f64();
    Ok(o)
}

/// `phantom replay BAG --node record --out OUT`: the recorder of `--params` (section
/// `record:`; its `output` is not used, `--out` is).
pub fn run(a: &ReplayArgs, ros_args: &RosArgs, out: &Path) -> Result<()> {
    if a.model.is_some() {
        return Err(anyhow!("--model: the recorder has no model"));
    }
    let p: RecordParams = phantom::params::load("record", ros_args)?;
    let o = replay(&p, &a.bag, out).with_context(|| format!("replaying {}", a.bag.display()))?;
    for d in &o.damage {
        eprintln!("phantom: warning: {d}");
    }
    for r in o.refused.iter().take(5) {
        eprintln!("phantom: warning: not recorded: {r}");
    }
    if o.refused.len() > 5 {
        eprintln!(
            "phantom: warning: {} more messages not recorded",
            o.refused.len() - 5
        );
    }
    for (topic, n) in &o.not_recorded {
        eprintln!(
            "phantom: note: {topic}: {n} messages not recorded (not in the parameters' topics)"
        );
    }
    if p.split_size_bytes > 0 || p.split_duration_s > 0.0 {
        eprintln!("phantom: note: the parameters split the bag; the replay writes one file");
    }
    let what = format!("{} recorded", o.recorded);
    super::twin::say_replayed((o.bag_s, o.wall_s), o.messages_in, &what, out);
    let c = &o.comparison;
    eprintln!(
        "phantom: vs {}: {} of {} messages identical (topic, sequence, log and publish time, \
         payload bytes, in order; the replay wrote {}); channels: {}{}",
        a.bag.display(),
        c.identical,
        c.messages[0],
        c.messages[1],
        if c.channel_differences.is_empty() {
            "the same".to_owned()
        } else {
            c.channel_differences.join(", ")
        },
        c.first_difference
            .as_ref()
            .map(|d| format!("; first difference: {d}"))
            .unwrap_or_default()
    );
    super::twin::write_report(a.report.as_deref(), &o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_msgs::{Imu, RosMessage, Twist};

    fn params() -> RecordParams {
        RecordParams {
            topics: [
                ("/cmd_vel", Twist::TYPE_NAME),
                ("/bno055/imu", Imu::TYPE_NAME),
            ]
            .into_iter()
            .map(|(a, b)| (a.to_owned(), b.to_owned()))
            .collect(),
            ..RecordParams::default()
        }
    }

    /// A bag as the recorder with `params` writes it.
    fn live_bag(path: &Path) {
        let p = params();
        let mut pipeline = RecordPipeline::new(&p.topics).expect("recorder");
        let mut w = BagWriter::create(path, WriterSettings::default()).expect("bag");
        let cmd = w
            .add_raw_topic(recorded_topic("/cmd_vel", Twist::TYPE_NAME).expect("topic"))
            .expect("cmd");
        for k in 0..50u64 {
            let twist = Twist::planar(0.01 * k as f64, -0.2);
            let e = pipeline
                .take("/cmd_vel", &twist, 1_000 + k * 100, Some(990 + k * 100))
                .expect("entry");
            w.write_raw(cmd, &e.cdr, e.log_ns, e.publish_ns)
                .expect("write");
        }
        w.finish().expect("finish");
    }

    #[test]
    fn the_recorders_bag_comes_again_from_its_inputs_and_a_change_shows() {
        let dir = tempfile::tempdir().expect("dir");
        let live = dir.path().join("live.mcap");
        live_bag(&live);
        let out = dir.path().join("replay.mcap");
        let o = replay(&params(), &live, &out).expect("replay");
        assert!(o.comparison.same(), "{:?}", o.comparison);
        assert_eq!((o.recorded, o.comparison.identical), (50, 50));
        // A recorder without /cmd_vel in its parameters writes another bag, and it shows.
        let mut fewer = params();
        fewer.topics.remove("/cmd_vel");
        let o = replay(&fewer, &live, &out).expect("replay");
        assert!(!o.comparison.same());
        assert_eq!(o.not_recorded["/cmd_vel"], 50);
        assert_eq!(o.comparison.messages, [50, 0], "{:?}", o.comparison);
        assert_eq!(
            o.comparison.channel_differences,
            ["/cmd_vel: only in the first"]
        );
    }
}
