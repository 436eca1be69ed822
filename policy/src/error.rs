//! Typed errors. Every failure on outside data (a file, a config, an observation) is one of
//! these, with the path or field that caused it; nothing here panics.

use std::path::PathBuf;

use crate::contract::Role;

/// A model's contract is missing, malformed, or does not match the configuration.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ContractError {
    /// The file has no `phantom.contract_version`: not a Phantom export.
    #[error("no Phantom contract in metadata_props (missing `phantom.contract_version`): not a Phantom model export")]
    NoContract,
    /// A contract version this build does not read.
    #[error("contract version {found} is not supported (this build reads {supported})")]
    Version {
        /// Version in the file.
        found: u32,
        /// Version this crate reads.
        supported: u32,
    },
    /// A key the file's role must carry is absent.
    #[error("missing metadata key `{key}` (required for a {role:?} file)")]
    MissingKey {
        /// The key.
        key: &'static str,
        /// The file's role.
        role: Role,
    },
    /// A key has a value that does not parse.
    #[error("metadata key `{key}` = {value:?}: expected {expected}")]
    BadValue {
        /// The key.
        key: &'static str,
        /// Its value in the file.
        value: String,
        /// What would have been accepted.
        expected: String,
    },
    /// The model was made for something other than what the node is configured for.
    #[error("model contract mismatch on `{field}`: the model says {model}, the node is configured for {configured}")]
    Mismatch {
        /// The differing field (its metadata key).
        field: &'static str,
        /// The model's value.
        model: String,
        /// The configured value.
        configured: String,
    },
    /// The encoder and decoder files disagree.
    #[error("encoder and decoder disagree on `{field}`: encoder {encoder}, decoder {decoder}")]
    PairMismatch {
        /// The differing field.
        field: &'static str,
        /// The encoder's value.
        encoder: String,
        /// The decoder's value.
        decoder: String,
    },
    /// A file was given where another role was expected (e.g. decoder passed as encoder).
    #[error("expected a {expected:?} file, found a {found:?} file")]
    WrongRole {
        /// Role the caller asked for.
        expected: Role,
        /// Role the file states.
        found: Role,
    },
}

/// Loading or running a policy failed.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The model file could not be read.
    #[error("cannot read model {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX ModelProto (corrupt or truncated file).
    #[error("{path} is not a valid ONNX model (corrupt or truncated?): {source}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The protobuf error.
        source: prost::DecodeError,
    },
    /// The contract is missing, malformed or mismatched.
    #[error("{path}: {source}")]
    Contract {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: ContractError,
    },
    /// The graph's inputs/outputs do not match the contract.
    #[error("{path}: tensor `{tensor}`: {problem}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        tensor: String,
        /// What is wrong (missing, wrong shape or type), with the expected and found values.
        problem: String,
    },
    /// tract refused the graph (unsupported op, inconsistent shapes) or failed to run it.
    #[error("{path}: tract: {message}")]
    Tract {
        /// The file.
        path: PathBuf,
        /// tract's error chain.
        message: String,
    },
    /// The observation handed to `step` has the wrong length.
    #[error("observation has {found} values, the model expects {expected}")]
    ObsLength {
        /// What the contract says.
        expected: usize,
        /// What was passed.
        found: usize,
    },
    /// An input or output contains NaN or infinity.
    #[error("non-finite value in {what} at index {index}")]
    NonFinite {
        /// `observation`, `last_action`, `latent`, or `action`.
        what: &'static str,
        /// First offending index.
        index: usize,
    },
}
