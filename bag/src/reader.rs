//! [`BagReader`]: streaming reads in log-time order, with a tolerant mode for damaged bags.
//!
//! With a summary (a bag that was finished), chunks are visited through the chunk index in
//! order of their first log time and merged, so messages come out in log-time order across
//! topics and chunks, while only the chunks overlapping the current time are in memory; the
//! index also lets topic and time filters skip whole chunks without reading them. Without a
//! summary (a recorder that was killed), records are scanned from the start; messages are then
//! sorted within each chunk, which is global log-time order for any bag written in receive
//! order (ours and rosbag2's).
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek};
use std::path::Path;
use std::sync::Arc;

use mcap::records::{op, ChunkIndex, Record};
use mcap::sans_io::{SummaryReadEvent, SummaryReader};

use crate::chunk::{self, ChunkDecoder, DecodedChunk};
use crate::error::BagError;
use crate::message::{BagMessage, ChannelInfo, Filter};
use crate::prefetch::{load_chunk, Prefetcher};
use crate::scan::{ScanEnd, Scanner, MAX_RECORD_BYTES};

/// Chunks each prefetch worker of an indexed read decodes ahead, by default (see
/// [`crate::prefetch`]).
pub const DEFAULT_PREFETCH_CHUNKS: usize = 2;

/// Prefetch workers of an indexed read, by default: two, so a plain read decodes on both
/// cores of a small machine and a replay decodes beside its pipeline.
pub const DEFAULT_PREFETCH_WORKERS: usize = 2;

/// What to do on damage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadMode {
    /// Yield an error naming the offset, then stop.
    #[default]
    Strict,
    /// Skip a chunk whose bytes are bad but whose framing is intact; stop quietly at a
    /// truncation. What happened is in [`Messages::report`].
    Tolerant,
}

/// Where and why reading stopped early, or a damaged chunk that was skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset of the damaged or incomplete record.
    pub offset: u64,
    /// What was wrong.
    pub reason: String,
}

/// How much of a bag was read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// File size, bytes.
    pub file_bytes: u64,
    /// Bytes up to the end of the last record read intact (the recoverable prefix).
    pub good_bytes: u64,
    /// Messages handed out.
    pub messages: u64,
    /// Chunks read intact.
    pub chunks: u64,
    /// Chunks skipped because their content was damaged (tolerant mode).
    pub skipped_chunks: Vec<Damage>,
    /// Why reading stopped before the end, if it did.
    pub stopped: Option<Damage>,
    /// True when the file ended properly (data end or footer record reached, or read by index).
    pub complete: bool,
    /// Message-index records that disagree with the chunk before them, or do not parse (a
    /// linear read checks each one; the messages themselves are intact, so nothing is lost,
    /// but a reader that seeks by these indexes would find the wrong records).
    pub damaged_indexes: Vec<Damage>,
    /// Bytes of message-index records an indexed read passed over unread: it finds each
    /// chunk through the summary's chunk index and reads the whole chunk, so it never needs
    /// them, and damage there goes unseen. [`BagReader::scan`] reads and checks them.
    pub unread_index_bytes: u64,
}

impl ReadReport {
    /// True when nothing was lost and every record that was read was intact.
    pub fn is_clean(&self) -> bool {
        self.complete
            && self.stopped.is_none()
            && self.skipped_chunks.is_empty()
            && self.damaged_indexes.is_empty()
    }

    /// What the read passed over without checking, as a sentence, if anything.
    pub fn unread_note(&self) -> Option<String> {
        (self.unread_index_bytes > 0).then(|| {
            format!(
                "{} bytes of message-index records were not read (chunks are found through the \
                 summary's chunk index); `phantom bag info --verify` checks them",
                self.unread_index_bytes
            )
        })
    }
}

/// An open bag.
#[derive(Debug)]
pub struct BagReader {
    path: Arc<Path>,
    file_len: u64,
    header: Option<(String, String)>,
    summary: Option<mcap::Summary>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    prefetch_chunks: usize,
}

impl BagReader {
    /// Opens a bag: checks the magic and reads the summary if the bag has one (a missing or
    /// damaged summary is not an error: reading then scans the file).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let mut scanner = Scanner::open(path)?;
        let file_len = scanner.file_len();
        let header = match scanner.next_record() {
            Ok(Ok((_, op::HEADER, body))) => match mcap::parse_record(op::HEADER, &body) {
                Ok(Record::Header(h)) => Some((h.profile, h.library)),
                _ => None,
            },
            _ => None,
        };
        let summary = read_summary(path).ok().flatten();
        let mut r = Self {
            path: Arc::from(path),
            file_len,
            header,
            summary,
            channels: HashMap::new(),
            metadata: Vec::new(),
            prefetch_chunks: DEFAULT_PREFETCH_CHUNKS,
        };
        if let Some(s) = &r.summary {
            for (id, c) in &s.channels {
                r.channels.insert(*id, Arc::new(channel_info(c)));
            }
            let indexes = s.metadata_indexes.clone();
            for index in indexes {
                if let Ok(m) = read_metadata(path, &index) {
                    r.metadata.push(m);
                }
            }
        }
        Ok(r)
    }

    /// How many chunks each prefetch worker of an indexed read decodes ahead; 0 decodes on
    /// the caller's thread. The messages are the same either way.
    pub fn set_prefetch_chunks(&mut self, chunks: usize) {
        self.prefetch_chunks = chunks;
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// File size, bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// `(profile, library)` from the header record.
    pub fn header(&self) -> Option<(&str, &str)> {
        self.header.as_ref().map(|(p, l)| (p.as_str(), l.as_str()))
    }

    /// The summary section, if the bag was finished.
    pub fn mcap_summary(&self) -> Option<&mcap::Summary> {
        self.summary.as_ref()
    }

    /// Metadata records (`rosbag2` among them) found through the summary.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// Channels known from the summary.
    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.values()
    }

    /// Messages passing `filter`, in log-time order; errors on damage (see [`ReadMode`]).
    pub fn messages(&self, filter: Filter) -> Result<Messages, BagError> {
        self.messages_with(filter, ReadMode::Strict)
    }

    /// Messages passing `filter`, recovering what can be recovered.
    pub fn messages_tolerant(&self, filter: Filter) -> Result<Messages, BagError> {
        self.messages_with(filter, ReadMode::Tolerant)
    }

    /// Messages with an explicit mode; uses the chunk index when the bag has one.
    pub fn messages_with(&self, filter: Filter, mode: ReadMode) -> Result<Messages, BagError> {
        match &self.summary {
            Some(s) if !s.chunk_indexes.is_empty() || stats_say_empty(s) => {
                self.indexed(s, filter, mode)
            }
            _ => self.scan(filter, mode),
        }
    }

    /// Reads every record from the start, ignoring the summary: checks every chunk's CRC.
    pub fn scan(&self, filter: Filter, mode: ReadMode) -> Result<Messages, BagError> {
        let scanner = Scanner::open(&self.path)?;
        // Skip the header record; damage there shows up as the first record's error.
        let good = scanner.position();
        let report = ReadReport {
            file_bytes: self.file_len,
            good_bytes: good,
            ..ReadReport::default()
        };
        Ok(Messages {
            path: Arc::clone(&self.path),
            scanner,
            filter,
            mode,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            source: Source::Linear {
                pending: VecDeque::new(),
                last_chunk: None,
            },
            report,
            ended: false,
            metadata: Vec::new(),
            decoder: ChunkDecoder::default(),
            prefetch: None,
            prefetch_depth: 0,
        })
    }

    fn indexed(
        &self,
        summary: &mcap::Summary,
        filter: Filter,
        mode: ReadMode,
    ) -> Result<Messages, BagError> {
        let wanted: Vec<u16> = self
            .channels
            .values()
            .filter(|c| filter.accepts_topic(&c.topic))
            .map(|c| c.id)
            .collect();
        let mut chunks: Vec<ChunkIndex> = summary
            .chunk_indexes
            .iter()
            .filter(|c| filter.overlaps(c.message_start_time, c.message_end_time))
            .filter(|c| {
                c.message_index_offsets.is_empty()
                    || wanted
                        .iter()
                        .any(|id| c.message_index_offsets.contains_key(id))
            })
            .cloned()
            .collect();
        chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        let unread_index_bytes = chunks.iter().map(|c| c.message_index_length).sum();
        let scanner = Scanner::open(&self.path)?;
        Ok(Messages {
            path: Arc::clone(&self.path),
            scanner,
            filter,
            mode,
            channels: self.channels.clone(),
            schemas: HashMap::new(),
            source: Source::Indexed {
                chunks,
                next: 0,
                heap: BinaryHeap::new(),
                loaded: HashMap::new(),
            },
            report: ReadReport {
                file_bytes: self.file_len,
                complete: true,
                unread_index_bytes,
                ..ReadReport::default()
            },
            ended: false,
            metadata: self.metadata.clone(),
            decoder: ChunkDecoder::default(),
            prefetch: None,
            prefetch_depth: self.prefetch_chunks,
        })
    }
}

fn stats_say_empty(s: &mcap::Summary) -> bool {
    s.stats.as_ref().is_some_and(|st| st.message_count == 0)
}

/// Reads the summary through its footer; `Ok(None)` when the bag has none.
fn read_summary(path: &Path) -> Result<Option<mcap::Summary>, BagError> {
    let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
    let len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(MAX_RECORD_BYTES as usize),
    );
    let corrupt = |detail: String| BagError::Corrupt {
        path: path.to_owned(),
        offset: len,
        detail,
    };
    // A damaged footer could point anywhere; bound the work rather than trust it.
    for _ in 0..10_000_000u32 {
        let Some(event) = reader.next_event() else {
            return Ok(reader.finish());
        };
        match event.map_err(|e| corrupt(format!("summary: {e}")))? {
            SummaryReadEvent::ReadRequest(n) => {
                let n = n.min(MAX_RECORD_BYTES as usize);
                let got = file
                    .read(reader.insert(n))
                    .map_err(|e| BagError::io(path, e))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| BagError::io(path, e))?;
                reader.notify_seeked(pos);
            }
        }
    }
    Err(corrupt("summary section does not end".into()))
}

type MetadataRecord = (String, BTreeMap<String, String>);

fn read_metadata(
    path: &Path,
    index: &mcap::records::MetadataIndex,
) -> Result<MetadataRecord, BagError> {
    let mut s = Scanner::open(path)?;
    s.seek(index.offset)?;
    match s.next_record()? {
        Ok((offset, op::METADATA, body)) => parse_metadata(&body).ok_or(BagError::Corrupt {
            path: path.to_owned(),
            offset,
            detail: "metadata record does not parse".into(),
        }),
        _ => Err(BagError::Corrupt {
            path: path.to_owned(),
            offset: index.offset,
            detail: "metadata index does not point to a metadata record".into(),
        }),
    }
}

fn parse_metadata(body: &[u8]) -> Option<MetadataRecord> {
    match mcap::parse_record(op::METADATA, body) {
        Ok(Record::Metadata(m)) => Some((m.name, m.metadata)),
        _ => None,
    }
}

fn channel_info(c: &mcap::Channel<'_>) -> ChannelInfo {
    let (type_name, schema_encoding, schema_data) = match &c.schema {
        Some(s) => (s.name.clone(), s.encoding.clone(), Arc::from(&s.data[..])),
        None => (String::new(), String::new(), Arc::from(&[][..])),
    };
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        type_name,
        schema_encoding,
        schema_data,
        message_encoding: c.message_encoding.clone(),
        metadata: c.metadata.clone(),
    }
}

struct LoadedChunk {
    chunk: DecodedChunk,
    remaining: usize,
}

enum Source {
    Indexed {
        chunks: Vec<ChunkIndex>,
        next: usize,
        /// (log_time, chunk ordinal, message index in chunk), smallest first.
        heap: BinaryHeap<Reverse<(u64, usize, usize)>>,
        loaded: HashMap<usize, LoadedChunk>,
    },
    Linear {
        pending: VecDeque<BagMessage>,
        /// The last intact chunk's messages as its message indexes must list them:
        /// (channel, log time, record offset in the uncompressed chunk), in file order.
        last_chunk: Option<Vec<(u16, u64, u64)>>,
    },
}

/// Checks a message-index record against the messages of the chunk before it.
fn check_message_index(body: &[u8], chunk: &[(u16, u64, u64)]) -> Result<(), String> {
    let rec =
        mcap::parse_record(op::MESSAGE_INDEX, body).map_err(|e| format!("message index: {e}"))?;
    let Record::MessageIndex(index) = rec else {
        return Err("message index: not a message-index record".into());
    };
    let listed: Vec<(u64, u64)> = chunk
        .iter()
        .filter(|m| m.0 == index.channel_id)
        .map(|m| (m.1, m.2))
        .collect();
    if index.records.len() != listed.len() {
        return Err(format!(
            "message index of channel {} lists {} messages, its chunk holds {}",
            index.channel_id,
            index.records.len(),
            listed.len()
        ));
    }
    let mut entries: Vec<(u64, u64)> = index
        .records
        .iter()
        .map(|e| (e.log_time, e.offset))
        .collect();
    let mut want = listed;
    entries.sort_unstable();
    want.sort_unstable();
    match entries.iter().zip(&want).position(|(a, b)| a != b) {
        None => Ok(()),
        Some(k) => Err(format!(
            "message index of channel {}: entry (log time {}, offset {}) is no message of its chunk",
            index.channel_id, entries[k].0, entries[k].1
        )),
    }
}

/// Schema fields kept for channels met while scanning.
#[derive(Clone)]
struct SchemaRec {
    name: String,
    encoding: String,
    data: Arc<[u8]>,
}

/// The message iterator. Yields `Err` at most once (strict mode), then ends.
pub struct Messages {
    path: Arc<Path>,
    scanner: Scanner,
    filter: Filter,
    mode: ReadMode,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    schemas: HashMap<u16, SchemaRec>,
    source: Source,
    report: ReadReport,
    ended: bool,
    metadata: Vec<MetadataRecord>,
    decoder: ChunkDecoder,
    /// Started at the first chunk of an indexed read when `prefetch_depth` > 0.
    prefetch: Option<Prefetcher>,
    prefetch_depth: usize,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("path", &self.path)
            .field("filter", &self.filter)
            .field("mode", &self.mode)
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

impl Messages {
    /// How much has been read, and whether and where damage was met.
    pub fn report(&self) -> &ReadReport {
        &self.report
    }

    /// Channels seen so far (all of them, once the iterator is exhausted).
    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.values()
    }

    /// Metadata records seen so far.
    pub fn metadata(&self) -> &[MetadataRecord] {
        &self.metadata
    }

    /// Damage met: in strict mode it is returned, in tolerant mode recorded. `skippable`
    /// damage (a chunk whose framing is intact) lets a tolerant read go on.
    fn damage(&mut self, err: BagError, skippable: bool) -> Option<Result<BagMessage, BagError>> {
        let d = Damage {
            offset: err.offset().unwrap_or(self.report.good_bytes),
            reason: err.detail(),
        };
        match self.mode {
            ReadMode::Strict => {
                self.report.stopped = Some(d);
                self.ended = true;
                Some(Err(err))
            }
            ReadMode::Tolerant if skippable => {
                self.report.skipped_chunks.push(d);
                None
            }
            ReadMode::Tolerant => {
                self.report.stopped = Some(d);
                self.ended = true;
                None
            }
        }
    }

    fn make(&self, channel: &Arc<ChannelInfo>, chunk: &DecodedChunk, i: usize) -> BagMessage {
        build(
            Arc::clone(channel),
            &chunk.messages[i],
            &chunk.buf,
            &self.path,
        )
    }

    fn register_inline(&mut self, chunk: &DecodedChunk) -> Result<(), String> {
        for rec in &chunk.inline {
            let body = chunk.buf.get(rec.body.clone()).unwrap_or_default();
            self.register(rec.opcode, body)?;
        }
        Ok(())
    }

    fn register(&mut self, opcode: u8, body: &[u8]) -> Result<(), String> {
        match mcap::parse_record(opcode, body) {
            Ok(Record::Schema { header, data }) => {
                self.schemas.insert(
                    header.id,
                    SchemaRec {
                        name: header.name,
                        encoding: header.encoding,
                        data: Arc::from(&data[..]),
                    },
                );
                Ok(())
            }
            Ok(Record::Channel(c)) => {
                if self.channels.contains_key(&c.id) {
                    return Ok(());
                }
                let s = self.schemas.get(&c.schema_id).cloned();
                if s.is_none() && c.schema_id != 0 {
                    return Err(format!(
                        "channel {} ({}) names unknown schema {}",
                        c.id, c.topic, c.schema_id
                    ));
                }
                let s = s.unwrap_or(SchemaRec {
                    name: String::new(),
                    encoding: String::new(),
                    data: Arc::from(&[][..]),
                });
                self.channels.insert(
                    c.id,
                    Arc::new(ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        type_name: s.name,
                        schema_encoding: s.encoding,
                        schema_data: s.data,
                        message_encoding: c.message_encoding,
                        metadata: c.metadata,
                    }),
                );
                Ok(())
            }
            Ok(_) => Ok(()),
            Err(e) => Err(format!("record {opcode:#04x}: {e}")),
        }
    }

    /// Accepted message indices of a chunk, sorted by log time (stable).
    fn accepted(&self, chunk: &DecodedChunk) -> Result<Vec<usize>, String> {
        let mut idx = Vec::with_capacity(chunk.messages.len());
        for (i, m) in chunk.messages.iter().enumerate() {
            let Some(c) = self.channels.get(&m.header.channel_id) else {
                return Err(format!(
                    "message on unknown channel {}",
                    m.header.channel_id
                ));
            };
            if self.filter.accepts_topic(&c.topic) && self.filter.accepts_time(m.header.log_time) {
                idx.push(i);
            }
        }
        idx.sort_by_key(|&i| chunk.messages[i].header.log_time);
        Ok(idx)
    }

    fn next_indexed(&mut self) -> Option<Result<BagMessage, BagError>> {
        loop {
            let Source::Indexed {
                chunks,
                next,
                heap,
                loaded,
            } = &mut self.source
            else {
                return None;
            };
            let head = heap.peek().map(|Reverse(k)| *k);
            let load = match (chunks.get(*next), head) {
                (Some(c), Some((t, _, _))) => c.message_start_time <= t,
                (Some(_), None) => true,
                (None, _) => false,
            };
            if !load {
                let Reverse((_, ord, i)) = heap.pop()?;
                let Some(lc) = loaded.get_mut(&ord) else {
                    continue;
                };
                let m = lc.chunk.messages[i];
                let buf = Arc::clone(&lc.chunk.buf);
                lc.remaining -= 1;
                if lc.remaining == 0 {
                    loaded.remove(&ord);
                }
                let Some(channel) = self.channels.get(&m.header.channel_id).cloned() else {
                    continue;
                };
                self.report.messages += 1;
                return Some(Ok(build(channel, &m, &buf, &self.path)));
            }
            let ord = *next;
            *next += 1;
            let index = chunks[ord].clone();
            match self.load_indexed(ord, index.chunk_start_offset) {
                Ok(chunk) => {
                    if let Err(e) = self.register_inline(&chunk) {
                        let err = self.scanner.corrupt(index.chunk_start_offset, e);
                        if let Some(out) = self.damage(err, true) {
                            return Some(out);
                        }
                        continue;
                    }
                    let accepted = match self.accepted(&chunk) {
                        Ok(a) => a,
                        Err(e) => {
                            let err = self.scanner.corrupt(index.chunk_start_offset, e);
                            if let Some(out) = self.damage(err, true) {
                                return Some(out);
                            }
                            continue;
                        }
                    };
                    self.report.chunks += 1;
                    self.report.good_bytes = self
                        .report
                        .good_bytes
                        .max(index.chunk_start_offset + index.chunk_length);
                    let Source::Indexed { heap, loaded, .. } = &mut self.source else {
                        return None;
                    };
                    for &i in &accepted {
                        heap.push(Reverse((chunk.messages[i].header.log_time, ord, i)));
                    }
                    if !accepted.is_empty() {
                        loaded.insert(
                            ord,
                            LoadedChunk {
                                chunk,
                                remaining: accepted.len(),
                            },
                        );
                    }
                }
                Err(err) => {
                    let skippable = matches!(err, BagError::Corrupt { .. });
                    // A skipped chunk leaves the rest of the bag readable through the index.
                    if !skippable {
                        self.report.complete = false;
                    }
                    if let Some(out) = self.damage(err, skippable) {
                        return Some(out);
                    }
                    if self.ended {
                        return None;
                    }
                }
            }
        }
    }

    /// Chunk number `ord` of the indexed read (at `offset`): from the prefetcher, which
    /// delivers them in the same order, or loaded here when prefetching is off or has ended.
    fn load_indexed(&mut self, ord: usize, offset: u64) -> Result<DecodedChunk, BagError> {
        if self.prefetch.is_none() && self.prefetch_depth > 0 {
            if let Source::Indexed { chunks, .. } = &self.source {
                let offsets: Vec<u64> =
                    chunks[ord..].iter().map(|c| c.chunk_start_offset).collect();
                self.prefetch = Prefetcher::start(
                    &self.path,
                    &offsets,
                    DEFAULT_PREFETCH_WORKERS,
                    self.prefetch_depth,
                )
                .ok();
            }
            // Started or not, never try again: a failed start loads inline from here on.
            self.prefetch_depth = 0;
        }
        if let Some(p) = &mut self.prefetch {
            match p.next_chunk() {
                Some(chunk) => return chunk,
                None => self.prefetch = None,
            }
        }
        load_chunk(&mut self.scanner, &mut self.decoder, offset)
    }

    /// A message record outside any chunk (an unchunked bag), queued when it passes the
    /// filter; what the damage policy returns when it is malformed.
    fn lone_message(
        &mut self,
        offset: u64,
        end: u64,
        body: &[u8],
    ) -> Option<Result<BagMessage, BagError>> {
        self.report.good_bytes = end;
        if body.len() < 22 {
            let err = self
                .scanner
                .corrupt(offset, "message record too short".into());
            return self.damage(err, true);
        }
        // Reuse the chunk splitter by framing the lone record as a chunk body.
        let mut framed = Vec::with_capacity(body.len() + 9);
        framed.push(op::MESSAGE);
        framed.extend_from_slice(&(body.len() as u64).to_le_bytes());
        framed.extend_from_slice(body);
        let c = DecodedChunk {
            messages: vec![chunk::ChunkMessage {
                header: mcap::records::MessageHeader {
                    channel_id: u16::from_le_bytes([body[0], body[1]]),
                    sequence: u32::from_le_bytes([body[2], body[3], body[4], body[5]]),
                    log_time: u64::from_le_bytes(body[6..14].try_into().unwrap_or_default()),
                    publish_time: u64::from_le_bytes(body[14..22].try_into().unwrap_or_default()),
                },
                start: 9 + 22,
                end: framed.len(),
            }],
            buf: Arc::new(framed),
            inline: Vec::new(),
        };
        match self.accepted(&c) {
            Ok(acc) if !acc.is_empty() => {
                let id = c.messages[0].header.channel_id;
                if let Some(ch) = self.channels.get(&id).cloned() {
                    let m = self.make(&ch, &c, 0);
                    if let Source::Linear { pending, .. } = &mut self.source {
                        pending.push_back(m);
                    }
                }
            }
            Ok(_) => {}
            Err(e) => {
                let err = self.scanner.corrupt(offset, e);
                return self.damage(err, true);
            }
        }
        None
    }

    fn next_linear(&mut self) -> Option<Result<BagMessage, BagError>> {
        loop {
            if let Source::Linear { pending, .. } = &mut self.source {
                if let Some(m) = pending.pop_front() {
                    self.report.messages += 1;
                    return Some(Ok(m));
                }
            }
            if self.ended {
                return None;
            }
            let rec = match self.scanner.next_record() {
                Ok(r) => r,
                Err(err) => {
                    let skippable = false;
                    if let Some(out) = self.damage(err, skippable) {
                        return Some(out);
                    }
                    return None;
                }
            };
            let (offset, opcode, body) = match rec {
                Ok(r) => r,
                Err(ScanEnd::Footer) => {
                    self.report.complete = true;
                    self.ended = true;
                    continue;
                }
                Err(ScanEnd::Eof) => {
                    let at = self.scanner.position();
                    let err = self.scanner.truncated(
                        at,
                        "file ends without data-end and footer records (writer did not finish)"
                            .into(),
                    );
                    if let Some(out) = self.damage(err, false) {
                        return Some(out);
                    }
                    return None;
                }
            };
            let end = self.scanner.position();
            match opcode {
                op::CHUNK => {
                    // Skip chunks outside the time range without decompressing them.
                    let in_range = match mcap::parse_record(op::CHUNK, &body) {
                        Ok(Record::Chunk { header, .. }) => self
                            .filter
                            .overlaps(header.message_start_time, header.message_end_time),
                        _ => true,
                    };
                    let decoded = self.decoder.decode(&body, MAX_RECORD_BYTES);
                    self.scanner.recycle(body);
                    let outcome = decoded.and_then(|c| {
                        self.register_inline(&c)?;
                        let acc = if in_range {
                            self.accepted(&c)?
                        } else {
                            Vec::new()
                        };
                        Ok((c, acc))
                    });
                    match outcome {
                        Ok((c, acc)) => {
                            self.report.chunks += 1;
                            self.report.good_bytes = end;
                            let mut out = Vec::with_capacity(acc.len());
                            for i in acc {
                                let id = c.messages[i].header.channel_id;
                                if let Some(ch) = self.channels.get(&id).cloned() {
                                    out.push(self.make(&ch, &c, i));
                                }
                            }
                            if let Source::Linear {
                                pending,
                                last_chunk,
                            } = &mut self.source
                            {
                                pending.extend(out);
                                *last_chunk = Some(
                                    c.messages
                                        .iter()
                                        .map(|m| {
                                            let record = (m.start - 9 - 22) as u64;
                                            (m.header.channel_id, m.header.log_time, record)
                                        })
                                        .collect(),
                                );
                            }
                        }
                        Err(e) => {
                            let err = self.scanner.corrupt(offset, e);
                            // The record's length was sane, so the next record starts at `end`.
                            self.report.good_bytes = end;
                            if let Source::Linear { last_chunk, .. } = &mut self.source {
                                // Its indexes cannot be checked against a chunk that is lost.
                                *last_chunk = None;
                            }
                            if let Some(out) = self.damage(err, true) {
                                return Some(out);
                            }
                        }
                    }
                }
                op::SCHEMA | op::CHANNEL => match self.register(opcode, &body) {
                    Ok(()) => self.report.good_bytes = end,
                    Err(e) => {
                        let err = self.scanner.corrupt(offset, e);
                        if let Some(out) = self.damage(err, false) {
                            return Some(out);
                        }
                        return None;
                    }
                },
                op::MESSAGE => {
                    if let Some(out) = self.lone_message(offset, end, &body) {
                        return Some(out);
                    }
                }
                op::METADATA => {
                    if let Some(m) = parse_metadata(&body) {
                        self.metadata.push(m);
                    }
                    self.report.good_bytes = end;
                }
                op::DATA_END => {
                    self.report.good_bytes = end;
                    self.report.complete = true;
                    self.ended = true;
                }
                op::MESSAGE_INDEX => {
                    self.report.good_bytes = end;
                    if let Source::Linear {
                        last_chunk: Some(chunk),
                        ..
                    } = &self.source
                    {
                        if let Err(reason) = check_message_index(&body, chunk) {
                            self.report.damaged_indexes.push(Damage { offset, reason });
                        }
                    }
                }
                _ => self.report.good_bytes = end,
            }
        }
    }
}

impl Iterator for Messages {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.ended && matches!(self.source, Source::Indexed { .. }) {
            return None;
        }
        match self.source {
            Source::Indexed { .. } => self.next_indexed(),
            Source::Linear { .. } => self.next_linear(),
        }
    }
}

fn build(
    channel: Arc<ChannelInfo>,
    m: &chunk::ChunkMessage,
    buf: &Arc<Vec<u8>>,
    path: &Arc<Path>,
) -> BagMessage {
    BagMessage {
        channel,
        log_time: m.header.log_time,
        publish_time: m.header.publish_time,
        sequence: m.header.sequence,
        buf: Arc::clone(buf),
        range: m.range(),
        path: Arc::clone(path),
    }
}
