//! Record-by-record reading of an MCAP file from a byte offset, with a bounded buffer.
//!
//! Only the record being looked at is in memory (a chunk record is at most the chunk size the
//! writer chose, about 1 MiB for rosbag2 and for us), so a 2 GB bag streams in constant memory.
//! Every failure names the byte offset of the record that failed.
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::op;

use crate::error::BagError;

/// Records larger than this are treated as corrupt rather than allocated (a flipped bit in a
/// length field must not ask for terabytes). Chunks are ~1 MiB; a single huge message (a map)
/// gets its own chunk, still far below this.
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// Opcode + u64 length.
pub const RECORD_PREFIX: u64 = 9;

/// A record: `(offset, opcode, body)`.
pub type RawRecord = (u64, u8, Vec<u8>);

/// A sequential reader of top-level records.
#[derive(Debug)]
pub struct Scanner {
    path: PathBuf,
    file: BufReader<File>,
    pos: u64,
    len: u64,
    body: Vec<u8>,
    done: bool,
}

/// Why a scan ended.
#[derive(Debug)]
pub enum ScanEnd {
    /// A footer record (and the closing magic) was found.
    Footer,
    /// The file ended exactly at a record boundary without a footer (writer killed between
    /// records).
    Eof,
}

impl Scanner {
    /// Opens `path` and checks the leading magic; scanning starts after it.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let file = File::open(path).map_err(|e| BagError::io(path, e))?;
        let len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let mut s = Self {
            path: path.to_owned(),
            file: BufReader::with_capacity(1 << 20, file),
            pos: 0,
            len,
            body: Vec::new(),
            done: false,
        };
        let mut magic = [0u8; 8];
        if len < 8 || s.file.read_exact(&mut magic).is_err() || magic != mcap::MAGIC {
            return Err(BagError::NotMcap {
                path: path.to_owned(),
            });
        }
        s.pos = 8;
        Ok(s)
    }

    /// File size, bytes.
    pub fn file_len(&self) -> u64 {
        self.len
    }

    /// Offset of the next record.
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// Moves to `offset`, which must be the start of a record.
    pub fn seek(&mut self, offset: u64) -> Result<(), BagError> {
        self.file
            .seek(SeekFrom::Start(offset))
            .map_err(|e| BagError::io(&self.path, e))?;
        self.pos = offset;
        self.done = false;
        Ok(())
    }

    /// Hands a body buffer back for reuse by the next record.
    pub fn recycle(&mut self, body: Vec<u8>) {
        if body.capacity() > self.body.capacity() {
            self.body = body;
        }
    }

    /// The next record as `(offset, opcode, body)`, or how the scan ended. The body is owned
    /// (give it back with [`Self::recycle`] to avoid reallocating).
    pub fn next_record(&mut self) -> Result<Result<RawRecord, ScanEnd>, BagError> {
        if self.done {
            return Ok(Err(ScanEnd::Footer));
        }
        let offset = self.pos;
        let left = self.len.saturating_sub(offset);
        if left == 0 {
            return Ok(Err(ScanEnd::Eof));
        }
        if left < RECORD_PREFIX {
            return Err(self.truncated(offset, format!("{left} bytes where a record starts")));
        }
        let mut prefix = [0u8; 9];
        self.read_exact_at(offset, &mut prefix)?;
        let opcode = prefix[0];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&prefix[1..]);
        let body_len = u64::from_le_bytes(len_bytes);
        if opcode == 0 || (opcode > op::DATA_END && opcode < 0x80) {
            return Err(self.corrupt(offset, format!("invalid opcode {opcode:#04x}")));
        }
        if body_len > MAX_RECORD_BYTES {
            return Err(self.corrupt(
                offset,
                format!("record {opcode:#04x} claims {body_len} bytes"),
            ));
        }
        if body_len > left - RECORD_PREFIX {
            return Err(self.truncated(
                offset,
                format!(
                    "record {opcode:#04x} of {body_len} bytes, only {} left in the file",
                    left - RECORD_PREFIX
                ),
            ));
        }
        let n = body_len as usize;
        let mut body = std::mem::take(&mut self.body);
        body.resize(n, 0);
        self.read_exact_at(offset, &mut body)?;
        self.pos = offset + RECORD_PREFIX + body_len;
        if opcode == op::FOOTER {
            self.done = true;
        }
        Ok(Ok((offset, opcode, body)))
    }

    fn read_exact_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), BagError> {
        match self.file.read_exact(buf) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                // The file shrank under us (still being written, or cut).
                Err(self.truncated(offset, "file ended while reading the record".into()))
            }
            Err(e) => Err(BagError::io(&self.path, e)),
        }
    }

    /// An error for a truncated record at `offset`.
    pub fn truncated(&self, offset: u64, what: String) -> BagError {
        BagError::Truncated {
            path: self.path.clone(),
            offset,
            what,
        }
    }

    /// An error for a corrupt record at `offset`.
    pub fn corrupt(&self, offset: u64, detail: String) -> BagError {
        BagError::Corrupt {
            path: self.path.clone(),
            offset,
            detail,
        }
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
