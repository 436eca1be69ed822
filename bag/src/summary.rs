//! What is in a bag: topics, types, counts, time span — what `phantom bag info` prints.
use std::collections::BTreeMap;
use std::fmt;

use serde_json::{json, Value};

use crate::error::BagError;
use crate::message::Filter;
use crate::metadata;
use crate::qos;
use crate::reader::{BagReader, ReadMode, ReadReport};
use crate::writer::{QOS_KEY, TYPE_HASH_KEY};

/// One topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// Topic name.
    pub name: String,
    /// ROS type name.
    pub type_name: String,
    /// Messages.
    pub count: u64,
    /// Message encoding (`cdr`).
    pub serialization_format: String,
    /// `offered_qos_profiles` YAML.
    pub qos_yaml: String,
    /// `topic_type_hash`.
    pub type_hash: String,
}

/// A bag's contents.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagSummary {
    /// The file.
    pub path: String,
    /// File size, bytes.
    pub file_bytes: u64,
    /// Header profile (`ros2`).
    pub profile: String,
    /// Header library.
    pub library: String,
    /// Topics, by name.
    pub topics: Vec<TopicSummary>,
    /// All messages.
    pub message_count: u64,
    /// First log time, ns (0 for an empty bag).
    pub start_ns: u64,
    /// Last log time, ns.
    pub end_ns: u64,
    /// Chunks.
    pub chunk_count: u64,
    /// `ROS_DISTRO` from the rosbag2 metadata record, if present.
    pub ros_distro: Option<String>,
    /// True when a `rosbag2` metadata record with `serialized_metadata` is present.
    pub has_rosbag2_metadata: bool,
    /// `None`: taken from the summary section. `Some`: the file was scanned (no summary, or a
    /// verification was asked for) and this is what the scan found, damage included.
    pub scan: Option<ReadReport>,
}

impl BagSummary {
    /// Summarizes an open bag: from its summary section when it has one and `verify` is false,
    /// otherwise by scanning every record in tolerant mode (which checks every chunk's CRC).
    pub fn of(reader: &BagReader, verify: bool) -> Result<Self, BagError> {
        let (profile, library) = reader.header().unwrap_or(("", ""));
        let mut s = Self {
            path: reader.path().display().to_string(),
            file_bytes: reader.file_len(),
            profile: profile.to_owned(),
            library: library.to_owned(),
            topics: Vec::new(),
            message_count: 0,
            start_ns: 0,
            end_ns: 0,
            chunk_count: 0,
            ros_distro: None,
            has_rosbag2_metadata: false,
            scan: None,
        };
        let stats = reader.mcap_summary().and_then(|m| m.stats.clone());
        let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
        let metadata_records;
        match stats {
            Some(st) if !verify => {
                let summary = reader.mcap_summary();
                s.message_count = st.message_count;
                s.start_ns = st.message_start_time;
                s.end_ns = st.message_end_time;
                s.chunk_count = u64::from(st.chunk_count);
                for c in reader.channels() {
                    let n = st.channel_message_counts.get(&c.id).copied().unwrap_or(0);
                    add(&mut topics, c, n);
                }
                let _ = summary;
                metadata_records = reader.metadata().to_vec();
            }
            _ => {
                let mut it = reader.scan(Filter::all(), ReadMode::Tolerant)?;
                let mut bounds: Option<(u64, u64)> = None;
                let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
                for m in it.by_ref() {
                    let Ok(m) = m else { break };
                    *counts.entry(m.channel.id).or_default() += 1;
                    bounds = Some(match bounds {
                        None => (m.log_time, m.log_time),
                        Some((a, b)) => (a.min(m.log_time), b.max(m.log_time)),
                    });
                }
                for c in it.channels() {
                    add(&mut topics, c, counts.get(&c.id).copied().unwrap_or(0));
                }
                s.message_count = counts.values().sum();
                (s.start_ns, s.end_ns) = bounds.unwrap_or((0, 0));
                s.chunk_count = it.report().chunks;
                s.scan = Some(it.report().clone());
                metadata_records = it.metadata().to_vec();
            }
        }
        for (name, m) in &metadata_records {
            if name == metadata::RECORD_NAME {
                s.has_rosbag2_metadata |= m.contains_key(metadata::SERIALIZED_METADATA);
                if let Some(d) = m.get(metadata::ROS_DISTRO_KEY) {
                    s.ros_distro = Some(d.clone());
                }
            }
        }
        s.topics = topics.into_values().collect();
        Ok(s)
    }

    /// Last minus first log time, ns.
    pub fn duration_ns(&self) -> u64 {
        self.end_ns.saturating_sub(self.start_ns)
    }

    /// The summary as JSON (for `info --json`).
    pub fn to_json(&self) -> Value {
        let topics: Vec<Value> = self
            .topics
            .iter()
            .map(|t| {
                json!({
                    "topic": t.name,
                    "type": t.type_name,
                    "count": t.count,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": t.qos_yaml,
                    "type_hash": t.type_hash,
                })
            })
            .collect();
        let scan = self.scan.as_ref().map(|r| {
            json!({
                "complete": r.complete,
                "clean": r.is_clean(),
                "good_bytes": r.good_bytes,
                "file_bytes": r.file_bytes,
                "messages": r.messages,
                "chunks": r.chunks,
                "skipped_chunks": r.skipped_chunks.iter()
                    .map(|d| json!({"offset": d.offset, "reason": d.reason})).collect::<Vec<_>>(),
                "damaged_indexes": r.damaged_indexes.iter()
                    .map(|d| json!({"offset": d.offset, "reason": d.reason})).collect::<Vec<_>>(),
                "stopped": r.stopped.as_ref().map(|d| json!({"offset": d.offset, "reason": d.reason})),
            })
        });
        json!({
            "path": self.path,
            "file_bytes": self.file_bytes,
            "profile": self.profile,
            "library": self.library,
            "ros_distro": self.ros_distro,
            "rosbag2_metadata": self.has_rosbag2_metadata,
            "message_count": self.message_count,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_ns": self.duration_ns(),
            "chunk_count": self.chunk_count,
            "topics": topics,
            "scan": scan,
        })
    }
}

fn add(topics: &mut BTreeMap<String, TopicSummary>, c: &crate::ChannelInfo, n: u64) {
    let e = topics
        .entry(c.topic.clone())
        .or_insert_with(|| TopicSummary {
            name: c.topic.clone(),
            type_name: c.type_name.clone(),
            count: 0,
            serialization_format: c.message_encoding.clone(),
            qos_yaml: c.metadata.get(QOS_KEY).cloned().unwrap_or_default(),
            type_hash: c.metadata.get(TYPE_HASH_KEY).cloned().unwrap_or_default(),
        });
    e.count += n;
}

fn secs(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn size(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= 1024.0 * 1024.0 * 1024.0 {
        format!("{:.1} GiB", b / (1024.0 * 1024.0 * 1024.0))
    } else if b >= 1024.0 * 1024.0 {
        format!("{:.1} MiB", b / (1024.0 * 1024.0))
    } else if b >= 1024.0 {
        format!("{:.1} KiB", b / 1024.0)
    } else {
        format!("{bytes} B")
    }
}

impl fmt::Display for BagSummary {
    /// The layout of `ros2 bag info`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "Files:             {}", self.path)?;
        writeln!(f, "Bag size:          {}", size(self.file_bytes))?;
        writeln!(f, "Storage id:        mcap")?;
        writeln!(
            f,
            "ROS Distro:        {}",
            self.ros_distro.as_deref().unwrap_or("unknown")
        )?;
        writeln!(f, "Duration:          {}s", secs(self.duration_ns()))?;
        writeln!(
            f,
            "Start:             {} (s since epoch)",
            secs(self.start_ns)
        )?;
        writeln!(
            f,
            "End:               {} (s since epoch)",
            secs(self.end_ns)
        )?;
        writeln!(f, "Messages:          {}", self.message_count)?;
        let mut first = true;
        for t in &self.topics {
            let label = if first {
                "Topic information: "
            } else {
                "                   "
            };
            first = false;
            let rel = qos::first_value(&t.qos_yaml, "reliability").unwrap_or("?");
            let dur = qos::first_value(&t.qos_yaml, "durability").unwrap_or("?");
            writeln!(
                f,
                "{label}Topic: {} | Type: {} | Count: {} | Serialization Format: {} | QoS: {rel}/{dur}",
                t.name, t.type_name, t.count, t.serialization_format
            )?;
        }
        if self.topics.is_empty() {
            writeln!(f, "Topic information: ")?;
        }
        if let Some(r) = &self.scan {
            writeln!(
                f,
                "Recovery:          read {} of {} bytes intact: {} messages in {} chunks",
                r.good_bytes, r.file_bytes, r.messages, r.chunks
            )?;
            for d in &r.skipped_chunks {
                writeln!(
                    f,
                    "                   skipped damaged chunk at byte {}: {}",
                    d.offset, d.reason
                )?;
            }
            for d in &r.damaged_indexes {
                writeln!(
                    f,
                    "                   damaged message index at byte {} (messages intact): {}",
                    d.offset, d.reason
                )?;
            }
            match &r.stopped {
                Some(d) => writeln!(
                    f,
                    "                   stopped at byte {}: {}",
                    d.offset, d.reason
                )?,
                None if r.is_clean() => {
                    writeln!(f, "                   bag is complete and undamaged")?
                }
                None => {}
            }
        }
        Ok(())
    }
}
