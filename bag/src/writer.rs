//! [`BagWriter`]: MCAP files with rosbag2's conventions.
//!
//! Times are injected: `log_time` is when the recorder received the message, `publish_time`
//! the source's time (header stamp or publisher time), both ns since the epoch. There is no
//! clock in here, so writing the same inputs twice gives the same bytes.
//!
//! Chunks are built in memory and written whole (the `mcap` writer's no-seek mode) to an
//! unbuffered file: whatever happens to the process, the file on disk ends at a record
//! boundary after the last complete chunk or inside the one being written, never with a
//! half-patched chunk header. The reader's tolerant mode recovers everything before that.
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata};
use phantom_msgs::{cdr, RosMessage};

use crate::error::BagError;
use crate::metadata::{self, BagMetadata, FileEntry, TopicEntry};
use crate::qos::{self, QosProfile};
use crate::settings::{ChunkCompression, WriterSettings};

/// Channel metadata key for the QoS YAML.
pub const QOS_KEY: &str = "offered_qos_profiles";
/// Channel metadata key for the RIHS01 hash.
pub const TYPE_HASH_KEY: &str = "topic_type_hash";

/// A topic added to a writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(usize);

/// A topic given by its schema rather than by a Rust type: what a copy of an unknown type needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawTopic {
    /// Topic name.
    pub name: String,
    /// Schema name, the ROS type name (`pkg/msg/Name`).
    pub type_name: String,
    /// Schema encoding (`ros2msg`, or `ros2idl`).
    pub schema_encoding: String,
    /// Schema data: the concatenated definition.
    pub schema_data: Vec<u8>,
    /// Message encoding (`cdr`).
    pub message_encoding: String,
    /// Channel metadata; `offered_qos_profiles` and `topic_type_hash` among it.
    pub metadata: BTreeMap<String, String>,
}

impl RawTopic {
    /// A ROS 2 topic of `type_name` with its definition text, QoS YAML and type hash.
    pub fn ros2(
        name: &str,
        type_name: &str,
        definition: &str,
        qos_yaml: &str,
        type_hash: &str,
    ) -> Self {
        let mut metadata = BTreeMap::new();
        metadata.insert(QOS_KEY.to_owned(), qos_yaml.to_owned());
        metadata.insert(TYPE_HASH_KEY.to_owned(), type_hash.to_owned());
        Self {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            schema_encoding: "ros2msg".into(),
            schema_data: definition.as_bytes().to_vec(),
            message_encoding: "cdr".into(),
            metadata,
        }
    }

    /// The topic of a channel read from a bag, schema and metadata included, to copy it
    /// into another bag unchanged (filter, replay).
    pub fn copy_of(c: &crate::message::ChannelInfo) -> Self {
        Self {
            name: c.topic.clone(),
            type_name: c.type_name.clone(),
            schema_encoding: c.schema_encoding.clone(),
            schema_data: c.schema_data.to_vec(),
            message_encoding: c.message_encoding.clone(),
            metadata: c.metadata.clone(),
        }
    }

    /// The topic a typed writer would add for `T` with these QoS profiles.
    pub fn of<T: RosMessage>(name: &str, qos: &[QosProfile]) -> Result<Self, BagError> {
        Ok(Self::ros2(
            name,
            T::TYPE_NAME,
            &T::full_definition()?,
            &qos::to_channel_yaml(qos),
            T::type_hash(),
        ))
    }
}

/// What a finished writer wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteReport {
    /// The files, in order.
    pub files: Vec<PathBuf>,
    /// Messages written.
    pub message_count: u64,
}

/// Counts the bytes that reached the file, for size-based splitting.
#[derive(Debug)]
struct CountingFile {
    file: File,
    written: Arc<AtomicU64>,
}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for CountingFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

struct OpenFile {
    path: PathBuf,
    writer: mcap::Writer<CountingFile>,
    written: Arc<AtomicU64>,
    /// mcap channel id per topic, added to this file lazily.
    channels: Vec<Option<u16>>,
    counts: Vec<u64>,
    bounds: Option<(u64, u64)>,
    /// Log time of the first message of the open chunk and the chunk's uncompressed estimate.
    chunk_start: Option<u64>,
    chunk_bytes: u64,
}

impl std::fmt::Debug for OpenFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenFile")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

/// Writes an MCAP bag (optionally split into several files) with rosbag2's conventions.
#[derive(Debug)]
pub struct BagWriter {
    base: PathBuf,
    settings: WriterSettings,
    topics: Vec<RawTopic>,
    by_name: HashMap<String, TopicId>,
    sequences: Vec<u32>,
    /// Whole-bag message counts per topic and log-time bounds.
    counts: Vec<u64>,
    bounds: Option<(u64, u64)>,
    open: Option<OpenFile>,
    next_index: u32,
    done: Vec<FileEntry>,
    paths: Vec<PathBuf>,
    failed: bool,
    scratch: Vec<u8>,
}

impl BagWriter {
    /// Creates the bag at `path` (with splitting: `<stem>_0.mcap` beside it).
    pub fn create(path: impl AsRef<Path>, settings: WriterSettings) -> Result<Self, BagError> {
        settings.validate()?;
        let mut w = Self {
            base: path.as_ref().to_owned(),
            settings,
            topics: Vec::new(),
            by_name: HashMap::new(),
            sequences: Vec::new(),
            counts: Vec::new(),
            bounds: None,
            open: None,
            next_index: 0,
            done: Vec::new(),
            paths: Vec::new(),
            failed: false,
            scratch: Vec::new(),
        };
        w.open_next()?;
        Ok(w)
    }

    /// The file currently being written.
    pub fn current_path(&self) -> Option<&Path> {
        self.open.as_ref().map(|f| f.path.as_path())
    }

    /// Adds a topic of type `T`; adding the same topic again with the same type is a no-op.
    pub fn add_topic<T: RosMessage>(
        &mut self,
        name: &str,
        qos: &[QosProfile],
    ) -> Result<TopicId, BagError> {
        if let Some(&id) = self.by_name.get(name) {
            return self.check_type(id, T::TYPE_NAME);
        }
        self.add_raw_topic(RawTopic::of::<T>(name, qos)?)
    }

    /// Adds a topic given by its schema (any type, known to Phantom or not).
    pub fn add_raw_topic(&mut self, topic: RawTopic) -> Result<TopicId, BagError> {
        if let Some(&id) = self.by_name.get(&topic.name) {
            return self.check_type(id, &topic.type_name);
        }
        let id = TopicId(self.topics.len());
        self.by_name.insert(topic.name.clone(), id);
        self.topics.push(topic);
        self.sequences.push(0);
        self.counts.push(0);
        if let Some(f) = self.open.as_mut() {
            f.channels.push(None);
            f.counts.push(0);
        }
        Ok(id)
    }

    /// The id of a topic already added.
    pub fn topic_id(&self, name: &str) -> Option<TopicId> {
        self.by_name.get(name).copied()
    }

    fn check_type(&self, id: TopicId, type_name: &str) -> Result<TopicId, BagError> {
        let existing = &self.topics[id.0].type_name;
        if existing == type_name {
            Ok(id)
        } else {
            Err(BagError::Topic {
                topic: self.topics[id.0].name.clone(),
                detail: format!("already added as {existing}, not {type_name}"),
            })
        }
    }

    /// Writes a typed message; an unknown topic is added with [`QosProfile::default`].
    pub fn write<T: RosMessage>(
        &mut self,
        topic: &str,
        msg: &T,
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), BagError> {
        let id = match self.by_name.get(topic) {
            Some(&id) => self.check_type(id, T::TYPE_NAME)?,
            None => self.add_topic::<T>(topic, &[QosProfile::default()])?,
        };
        let mut buf = std::mem::take(&mut self.scratch);
        let result = cdr::encode_into(T::TYPE_NAME, msg, &mut buf)
            .map_err(|source| BagError::Decode {
                path: self.base.clone(),
                topic: topic.to_owned(),
                log_time: log_time_ns,
                type_name: T::TYPE_NAME.to_owned(),
                source: Box::new(source),
            })
            .and_then(|()| self.write_raw(id, &buf, log_time_ns, publish_time_ns));
        self.scratch = buf;
        result
    }

    /// Writes a full CDR payload (encapsulation header included) on an added topic.
    pub fn write_raw(
        &mut self,
        id: TopicId,
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), BagError> {
        if self.failed {
            return Err(BagError::Finished {
                path: self.base.clone(),
            });
        }
        if id.0 >= self.topics.len() {
            return Err(BagError::Topic {
                topic: format!("#{}", id.0),
                detail: "not added to this writer".into(),
            });
        }
        if self.should_split(log_time_ns) {
            self.close_current()?;
            self.open_next()?;
        }
        let result = self.write_inner(id, data, log_time_ns, publish_time_ns);
        if result.is_err() {
            self.failed = true;
        }
        result
    }

    fn should_split(&self, log_time_ns: u64) -> bool {
        let (Some(f), split) = (&self.open, &self.settings.split) else {
            return false;
        };
        let Some((start, _)) = f.bounds else {
            return false;
        };
        let by_size = split
            .max_bytes
            .is_some_and(|max| f.written.load(Ordering::Relaxed) >= max);
        let by_time = split
            .max_duration_ns
            .is_some_and(|max| log_time_ns.saturating_sub(start) >= max);
        by_size || by_time
    }

    fn write_inner(
        &mut self,
        id: TopicId,
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), BagError> {
        let Some(f) = self.open.as_mut() else {
            return Err(BagError::Finished {
                path: self.base.clone(),
            });
        };
        let path = f.path.clone();
        let mcap_err = |source| BagError::Mcap {
            path: path.clone(),
            source: Box::new(source),
        };
        let channel_id = match f.channels[id.0] {
            Some(c) => c,
            None => {
                let t = &self.topics[id.0];
                let schema_id = f
                    .writer
                    .add_schema(&t.type_name, &t.schema_encoding, &t.schema_data)
                    .map_err(mcap_err)?;
                let c = f
                    .writer
                    .add_channel(schema_id, &t.name, &t.message_encoding, &t.metadata)
                    .map_err(mcap_err)?;
                f.channels[id.0] = Some(c);
                c
            }
        };
        // Mirror the mcap writer's size rule (it closes a chunk before the message that finds
        // it over target) so the duration rule below knows when a chunk starts.
        if f.chunk_bytes > self.settings.chunk_size_bytes {
            f.chunk_start = None;
            f.chunk_bytes = 0;
        }
        let chunk_start = *f.chunk_start.get_or_insert(log_time_ns);
        self.sequences[id.0] = self.sequences[id.0].wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequences[id.0],
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        f.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_err)?;
        // opcode + length + message header, then the payload.
        f.chunk_bytes += 9 + 22 + data.len() as u64;
        f.counts[id.0] += 1;
        self.counts[id.0] += 1;
        f.bounds = Some(extend(f.bounds, log_time_ns));
        self.bounds = Some(extend(self.bounds, log_time_ns));
        if let Some(max) = self.settings.max_chunk_duration_ns {
            if log_time_ns.saturating_sub(chunk_start) >= max {
                f.writer.flush().map_err(mcap_err)?;
                f.chunk_start = None;
                f.chunk_bytes = 0;
            }
        }
        Ok(())
    }

    /// Closes the open chunk and hands it to the OS, so a crash after this loses nothing
    /// written so far.
    pub fn flush(&mut self) -> Result<(), BagError> {
        if let Some(f) = self.open.as_mut() {
            f.writer.flush().map_err(|source| BagError::Mcap {
                path: f.path.clone(),
                source: Box::new(source),
            })?;
            f.chunk_start = None;
            f.chunk_bytes = 0;
        }
        Ok(())
    }

    /// Writes the rosbag2 metadata and the summary of the last file, and closes it.
    pub fn finish(mut self) -> Result<WriteReport, BagError> {
        self.close_current()?;
        Ok(WriteReport {
            files: self.paths.clone(),
            message_count: self.counts.iter().sum(),
        })
    }

    fn file_path(&self, index: u32) -> PathBuf {
        if !self.settings.split.enabled() {
            return self.base.clone();
        }
        let stem = self
            .base
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into());
        self.base.with_file_name(format!("{stem}_{index}.mcap"))
    }

    fn open_next(&mut self) -> Result<(), BagError> {
        let path = self.file_path(self.next_index);
        self.next_index += 1;
        let file = File::create(&path).map_err(|e| BagError::io(&path, e))?;
        let written = Arc::new(AtomicU64::new(0));
        let compression = match self.settings.compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::None => None,
        };
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("phantom_bag/", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(self.settings.zstd_level)
            .compression_threads(self.settings.compression_threads)
            .chunk_size(Some(self.settings.chunk_size_bytes))
            .disable_seeking(true);
        let writer = options
            .create(CountingFile {
                file,
                written: Arc::clone(&written),
            })
            .map_err(|source| BagError::Mcap {
                path: path.clone(),
                source: Box::new(source),
            })?;
        self.paths.push(path.clone());
        self.open = Some(OpenFile {
            path,
            writer,
            written,
            channels: vec![None; self.topics.len()],
            counts: vec![0; self.topics.len()],
            bounds: None,
            chunk_start: None,
            chunk_bytes: 0,
        });
        Ok(())
    }

    fn close_current(&mut self) -> Result<(), BagError> {
        let Some(mut f) = self.open.take() else {
            return Ok(());
        };
        let name = f
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (start, end) = f.bounds.unwrap_or((0, 0));
        self.done.push(FileEntry {
            path: name,
            starting_time_ns: start,
            duration_ns: end - start,
            message_count: f.counts.iter().sum(),
        });
        let (bag_start, bag_end) = self.bounds.unwrap_or((0, 0));
        let meta = BagMetadata {
            starting_time_ns: bag_start,
            duration_ns: bag_end - bag_start,
            message_count: self.counts.iter().sum(),
            topics: self
                .topics
                .iter()
                .zip(&self.counts)
                .map(|(t, &n)| TopicEntry {
                    name: t.name.clone(),
                    type_name: t.type_name.clone(),
                    serialization_format: t.message_encoding.clone(),
                    offered_qos_profiles: t.metadata.get(QOS_KEY).cloned().unwrap_or_default(),
                    type_description_hash: t
                        .metadata
                        .get(TYPE_HASH_KEY)
                        .cloned()
                        .unwrap_or_default(),
                    message_count: n,
                })
                .collect(),
            relative_file_paths: self.done.iter().map(|e| e.path.clone()).collect(),
            files: self.done.clone(),
        };
        let mut record = BTreeMap::new();
        record.insert(metadata::SERIALIZED_METADATA.to_owned(), meta.to_yaml());
        record.insert(
            metadata::ROS_DISTRO_KEY.to_owned(),
            metadata::ROS_DISTRO.to_owned(),
        );
        let path = f.path.clone();
        let mcap_err = |source| BagError::Mcap {
            path: path.clone(),
            source: Box::new(source),
        };
        f.writer
            .write_metadata(&Metadata {
                name: metadata::RECORD_NAME.to_owned(),
                metadata: record,
            })
            .map_err(mcap_err)?;
        f.writer.finish().map_err(mcap_err)?;
        Ok(())
    }
}

impl Drop for BagWriter {
    /// A writer dropped without `finish` (an early return, a panic elsewhere) still closes its
    /// file properly; errors cannot be reported from here, and the chunks already on disk stay
    /// readable either way.
    fn drop(&mut self) {
        let _ = self.close_current();
    }
}

fn extend(bounds: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    match bounds {
        None => (t, t),
        Some((a, b)) => (a.min(t), b.max(t)),
    }
}
