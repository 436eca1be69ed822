//! Loading the chunks of an indexed read ahead of the caller, on a worker thread.
//!
//! An indexed read knows, before it starts, every chunk it will visit and in which order.
//! Reading and decompressing them (file read, zstd, CRC) is most of a read's own cost, so a
//! worker with its own file handle loads the next few while the caller handles the current
//! one: a read that does real work per message (a replay running the pipeline) pays the
//! decompression on the other core. The worker yields the same chunks, in the same order, with
//! the same errors as loading them inline, so nothing downstream can tell the difference; it
//! holds at most `depth` decoded chunks (≈ 1 MiB each) besides the one it is decoding.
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

/// The worker and the receiving end of its queue.
#[derive(Debug)]
pub struct Prefetcher {
    chunks: Option<Receiver<Result<DecodedChunk, BagError>>>,
    worker: Option<JoinHandle<()>>,
}

impl Prefetcher {
    /// Starts loading the chunks at `offsets`, in that order, up to `depth` ahead.
    pub fn start(path: &Path, offsets: Vec<u64>, depth: usize) -> Result<Self, BagError> {
        let mut scanner = Scanner::open(path)?;
        let (tx, rx) = sync_channel(depth.max(1));
        let worker = std::thread::Builder::new()
            .name("bag-prefetch".into())
            .spawn(move || {
                let mut decoder = ChunkDecoder::default();
                for offset in offsets {
                    let chunk = load_chunk(&mut scanner, &mut decoder, offset);
                    // The reader was dropped or has stopped: nothing more to do.
                    if tx.send(chunk).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| BagError::io(path, e))?;
        Ok(Self {
            chunks: Some(rx),
            worker: Some(worker),
        })
    }

    /// The next chunk in `offsets` order; `None` once the worker has ended (all offsets
    /// delivered, or it died), in which case the caller loads inline.
    pub fn next_chunk(&mut self) -> Option<Result<DecodedChunk, BagError>> {
        self.chunks.as_ref()?.recv().ok()
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        // Closing the queue first makes a worker blocked on a full queue return.
        drop(self.chunks.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}
