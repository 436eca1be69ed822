//! One chunk record: decompressed, CRC-checked, split into its records.
//!
//! The CRC is checked before any message of the chunk is handed out, so a chunk with flipped
//! bytes is rejected whole rather than yielding garbage that happens to decode.
use std::ops::Range;
use std::sync::Arc;

use mcap::records::{op, ChunkHeader, MessageHeader};

/// A message inside a decoded chunk.
#[derive(Debug, Clone, Copy)]
pub struct ChunkMessage {
    /// Its header.
    pub header: MessageHeader,
    /// Payload range in the chunk's buffer.
    pub start: usize,
    /// End of the payload.
    pub end: usize,
}

impl ChunkMessage {
    /// The payload's range.
    pub fn range(&self) -> Range<usize> {
        self.start..self.end
    }
}

/// A schema or channel record met inside a chunk (raw body, parsed by the caller).
#[derive(Debug, Clone)]
pub struct InlineRecord {
    /// Opcode.
    pub opcode: u8,
    /// Range of its body in the buffer.
    pub body: Range<usize>,
}

/// A decoded chunk.
#[derive(Debug, Clone)]
pub struct DecodedChunk {
    /// The uncompressed records.
    pub buf: Arc<Vec<u8>>,
    /// Schemas and channels, in order.
    pub inline: Vec<InlineRecord>,
    /// Messages, in file order.
    pub messages: Vec<ChunkMessage>,
}

/// Decodes chunk records, keeping one zstd context for all of them (creating a context per
/// chunk was a visible share of a read).
#[derive(Default)]
pub struct ChunkDecoder {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl std::fmt::Debug for ChunkDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChunkDecoder").finish_non_exhaustive()
    }
}

impl ChunkDecoder {
    /// Decodes a chunk record body; `Err` carries what is wrong (the caller adds path and
    /// offset).
    pub fn decode(&mut self, body: &[u8], max_uncompressed: u64) -> Result<DecodedChunk, String> {
        let record =
            mcap::parse_record(op::CHUNK, body).map_err(|e| format!("chunk header: {e}"))?;
        let mcap::records::Record::Chunk { header, data } = record else {
            return Err("not a chunk".into());
        };
        let buf = self.decompress(&header, &data, max_uncompressed)?;
        if header.uncompressed_crc != 0 {
            let computed = crc32fast::hash(&buf);
            if computed != header.uncompressed_crc {
                return Err(format!(
                    "chunk CRC mismatch (stored {:08x}, computed {computed:08x})",
                    header.uncompressed_crc
                ));
            }
        }
        split(Arc::new(buf))
    }

    fn decompress(
        &mut self,
        header: &ChunkHeader,
        data: &[u8],
        max: u64,
    ) -> Result<Vec<u8>, String> {
        if header.uncompressed_size > max {
            return Err(format!(
                "chunk claims {} uncompressed bytes (limit {max})",
                header.uncompressed_size
            ));
        }
        let size = header.uncompressed_size as usize;
        match header.compression.as_str() {
            "" => {
                if data.len() != size {
                    return Err(format!(
                        "uncompressed chunk holds {} bytes, header says {size}",
                        data.len()
                    ));
                }
                Ok(data.to_vec())
            }
            "zstd" => {
                let zstd = match &mut self.zstd {
                    Some(z) => z,
                    None => self
                        .zstd
                        .insert(zstd::bulk::Decompressor::new().map_err(|e| format!("zstd: {e}"))?),
                };
                let mut out = Vec::with_capacity(size);
                let n = zstd
                    .decompress_to_buffer(data, &mut out)
                    .map_err(|e| format!("zstd: {e}"))?;
                if n != size {
                    return Err(format!("zstd chunk gave {n} bytes, header says {size}"));
                }
                Ok(out)
            }
            other => Err(format!("unsupported chunk compression `{other}`")),
        }
    }
}

fn split(buf: Arc<Vec<u8>>) -> Result<DecodedChunk, String> {
    let mut inline = Vec::new();
    let mut messages = Vec::new();
    let b = buf.as_slice();
    let mut at = 0usize;
    while at < b.len() {
        if b.len() - at < 9 {
            return Err(format!("record cut at chunk byte {at}"));
        }
        let opcode = b[at];
        let mut len = [0u8; 8];
        len.copy_from_slice(&b[at + 1..at + 9]);
        let len = u64::from_le_bytes(len);
        let start = at + 9;
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| start.checked_add(l))
            .filter(|&e| e <= b.len())
            .ok_or_else(|| {
                format!("record of {len} bytes overruns the chunk at chunk byte {at}")
            })?;
        match opcode {
            op::MESSAGE => {
                if end - start < 22 {
                    return Err(format!("message record too short at chunk byte {at}"));
                }
                let m = &b[start..end];
                let u16_at = |i: usize| u16::from_le_bytes([m[i], m[i + 1]]);
                let u32_at = |i: usize| u32::from_le_bytes([m[i], m[i + 1], m[i + 2], m[i + 3]]);
                let u64_at = |i: usize| {
                    let mut x = [0u8; 8];
                    x.copy_from_slice(&m[i..i + 8]);
                    u64::from_le_bytes(x)
                };
                messages.push(ChunkMessage {
                    header: MessageHeader {
                        channel_id: u16_at(0),
                        sequence: u32_at(2),
                        log_time: u64_at(6),
                        publish_time: u64_at(14),
                    },
                    start: start + 22,
                    end,
                });
            }
            op::SCHEMA | op::CHANNEL => inline.push(InlineRecord {
                opcode,
                body: start..end,
            }),
            _ => {}
        }
        at = end;
    }
    Ok(DecodedChunk {
        buf,
        inline,
        messages,
    })
}
