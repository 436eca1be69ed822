//! Writer settings, with the defaults the tests and the README use.
use crate::error::BagError;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// zstd (what `ros2 bag record -s mcap` writes with its default storage config in Jazzy).
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// When to start the next file of a split bag. Both unset: one file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SplitSettings {
    /// Start a new file once the current one holds about this many bytes (checked per chunk).
    pub max_bytes: Option<u64>,
    /// Start a new file once the current one spans this much log time, ns.
    pub max_duration_ns: Option<u64>,
}

impl SplitSettings {
    /// True when either limit is set.
    pub fn enabled(&self) -> bool {
        self.max_bytes.is_some() || self.max_duration_ns.is_some()
    }
}

/// How a [`crate::BagWriter`] lays out its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterSettings {
    /// Target uncompressed chunk size, bytes. Default 768 KiB, the MCAP C++ writer's default
    /// that rosbag2 uses.
    pub chunk_size_bytes: u64,
    /// Chunk compression. Default zstd.
    pub compression: ChunkCompression,
    /// zstd level; 0 means zstd's default (3). Default 0.
    pub zstd_level: u32,
    /// zstd worker threads; 0 compresses on the caller's thread. Default 0, so recording cost
    /// stays on the recorder's thread and the output does not depend on the machine.
    pub compression_threads: u32,
    /// Close the open chunk once it spans this much log time, ns, so a killed recorder loses at
    /// most this much of a slow topic. Default 1 s. `None`: only by size.
    pub max_chunk_duration_ns: Option<u64>,
    /// Optional split into `<stem>_0.mcap`, `<stem>_1.mcap`, ...
    pub split: SplitSettings,
}

impl Default for WriterSettings {
    fn default() -> Self {
        Self {
            chunk_size_bytes: 768 * 1024,
            compression: ChunkCompression::Zstd,
            zstd_level: 0,
            compression_threads: 0,
            max_chunk_duration_ns: Some(1_000_000_000),
            split: SplitSettings::default(),
        }
    }
}

impl WriterSettings {
    /// Rejects settings that cannot produce a sensible bag, naming the field.
    pub fn validate(&self) -> Result<(), BagError> {
        if self.chunk_size_bytes == 0 {
            return Err(BagError::Setting {
                field: "chunk_size_bytes",
                reason: "must be > 0".into(),
            });
        }
        if self.zstd_level > 22 {
            return Err(BagError::Setting {
                field: "zstd_level",
                reason: format!("{} is above zstd's maximum 22", self.zstd_level),
            });
        }
        if self.split.max_bytes == Some(0) {
            return Err(BagError::Setting {
                field: "split.max_bytes",
                reason: "must be > 0 when set".into(),
            });
        }
        if self.split.max_duration_ns == Some(0) {
            return Err(BagError::Setting {
                field: "split.max_duration_ns",
                reason: "must be > 0 when set".into(),
            });
        }
        Ok(())
    }
}
