//! Loading the chunks of an indexed read ahead of the caller, on a worker thread.
//!
//! An indexed read knows, before it starts, every chunk it will visit and in which order.
//! Reading and decompressing them (file read, zstd, CRC) is most of a read's own cost, so a
//! worker with its own file handle loads the next few while the caller handles the current
//! one: a read that does real work per message (a replay running the pipeline) pays the
//! decompression on another core, and a plain read (a copy, a dataset) decodes on several.
//! Worker `k` of `n` takes chunks `k, k + n, ...`, and the caller takes them round-robin, so
//! they come out in the same order, with the same contents and errors as loading them inline:
//! nothing downstream can tell the difference. Each worker holds at most `depth` decoded
//! chunks (≈ 1 MiB each) besides the one it is decoding.
use std::path::Path;
use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;

use mcap::records::op;

use crate::chunk::{ChunkDecoder, DecodedChunk};
use crate::error::BagError;
use crate::scan::{Scanner, MAX_RECORD_BYTES};

/// Loads and decodes the chunk record at `offset` (the chunk index's `chunk_start_offset`).
pub fn load_chunk(
    scanner: &mut Scanner,
    decoder: &mut ChunkDecoder,
    offset: u64,
) -> Result<DecodedChunk, BagError> {
    scanner.seek(offset)?;
    match scanner.next_record()? {
        Ok((at, op::CHUNK, body)) => {
            let decoded = decoder
                .decode(&body, MAX_RECORD_BYTES)
                .map_err(|e| scanner.corrupt(at, e));
            scanner.recycle(body);
            decoded
        }
        Ok((at, opcode, _)) => Err(scanner.corrupt(
            at,
            format!("chunk index points to a record {opcode:#04x}, not a chunk"),
        )),
        Err(_) => {
            Err(scanner.truncated(offset, "chunk index points past the end of the file".into()))
        }
    }
}

/// The workers and the receiving ends of their queues.
#[derive(Debug)]
pub struct Prefetcher {
    queues: Vec<Receiver<Result<DecodedChunk, BagError>>>,
    workers: Vec<JoinHandle<()>>,
    /// Ordinal of the next chunk handed out (its worker is `next % workers`).
    next: usize,
}

impl Prefetcher {
    /// Starts `workers` threads loading the chunks at `offsets`, in that order, each up to
    /// `depth` ahead.
    pub fn start(
        path: &Path,
        offsets: &[u64],
        workers: usize,
        depth: usize,
    ) -> Result<Self, BagError> {
        let workers = workers.clamp(1, offsets.len().max(1));
        let mut p = Self {
            queues: Vec::with_capacity(workers),
            workers: Vec::with_capacity(workers),
            next: 0,
        };
        for k in 0..workers {
            let mut scanner = Scanner::open(path)?;
            let mine: Vec<u64> = offsets.iter().skip(k).step_by(workers).copied().collect();
            let (tx, rx) = sync_channel(depth.max(1));
            let worker = std::thread::Builder::new()
                .name(format!("bag-prefetch-{k}"))
                .spawn(move || {
                    let mut decoder = ChunkDecoder::default();
                    for offset in mine {
                        let chunk = load_chunk(&mut scanner, &mut decoder, offset);
                        // The reader was dropped or has stopped: nothing more to do.
                        if tx.send(chunk).is_err() {
                            return;
                        }
                    }
                })
                .map_err(|e| BagError::io(path, e))?;
            p.queues.push(rx);
            p.workers.push(worker);
        }
        Ok(p)
    }

    /// The next chunk in `offsets` order; `None` once its worker has ended (all its offsets
    /// delivered, or it died), in which case the caller loads inline from here on.
    pub fn next_chunk(&mut self) -> Option<Result<DecodedChunk, BagError>> {
        let queue = self.queues.get(self.next % self.queues.len().max(1))?;
        let chunk = queue.recv().ok()?;
        self.next += 1;
        Some(chunk)
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        // Closing the queues first makes workers blocked on a full queue return.
        self.queues.clear();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}
