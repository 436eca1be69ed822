//! What can go wrong with a bag, always naming the file and, for damage, the byte offset.
use std::path::PathBuf;

use phantom_msgs::definition::DefinitionError;
use phantom_msgs::CdrError;

/// A bag could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The operating system refused (open, read, write, seek).
    #[error("{}: {source}", path.display())]
    Io {
        /// The bag file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file (no MCAP magic at byte 0)", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The file ends inside a record: the writer was killed, or the file was cut.
    #[error("{}: truncated at byte {offset}: {what}", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where the incomplete record starts.
        offset: u64,
        /// What was incomplete.
        what: String,
    },
    /// A record's bytes are inconsistent (bad CRC, bad length, undecodable chunk).
    #[error("{}: corrupt record at byte {offset}: {detail}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Start of the damaged record (for a chunk: the chunk record).
        offset: u64,
        /// What is wrong.
        detail: String,
    },
    /// A message's CDR does not decode as its schema's type.
    #[error("{}: {topic} at log_time {log_time} ({type_name}): {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Topic of the message.
        topic: String,
        /// Its log time, ns.
        log_time: u64,
        /// Its schema name.
        type_name: String,
        /// The CDR error (boxed: keeps `Result<_, BagError>` small on the hot path).
        source: Box<CdrError>,
    },
    /// Typed access asked for a type other than the channel's schema.
    #[error("{topic}: holds {actual}, not {requested}")]
    WrongType {
        /// Topic of the message.
        topic: String,
        /// The channel's schema name.
        actual: String,
        /// The type asked for.
        requested: &'static str,
    },
    /// The `mcap` writer failed.
    #[error("{}: writing MCAP: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The mcap crate's error (boxed, as above).
        source: Box<mcap::McapError>,
    },
    /// No rosbag2 definition for a type we were asked to write.
    #[error(transparent)]
    Definition(#[from] DefinitionError),
    /// A topic was written before being added, or added twice with different types.
    #[error("topic {topic}: {detail}")]
    Topic {
        /// The topic.
        topic: String,
        /// What is wrong.
        detail: String,
    },
    /// A setting is out of range.
    #[error("setting `{field}`: {reason}")]
    Setting {
        /// The field name.
        field: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// The writer was used after `finish` or after an earlier write failed.
    #[error("{}: writer already finished or failed", path.display())]
    Finished {
        /// The file.
        path: PathBuf,
    },
}

impl BagError {
    /// The byte offset of the damage, when the error is about damage.
    pub fn offset(&self) -> Option<u64> {
        match self {
            Self::Truncated { offset, .. } | Self::Corrupt { offset, .. } => Some(*offset),
            _ => None,
        }
    }

    /// What was wrong, without the file and offset the full message starts with (for a
    /// report that names them itself).
    pub fn detail(&self) -> String {
        match self {
            Self::Truncated { what, .. } => format!("truncated: {what}"),
            Self::Corrupt { detail, .. } => detail.clone(),
            other => other.to_string(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source,
        }
    }
}
