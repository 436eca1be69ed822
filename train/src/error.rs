//! Errors of the simulator.

/// Why the simulator's state could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A checkpoint cannot hold the simulator's state.
    #[error("simulator snapshot: {0}")]
    Snapshot(String),
}
