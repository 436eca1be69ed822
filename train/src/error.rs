//! Errors of the simulator.
use phantom_core::SettingsError;

/// Why a simulator could not be built or stepped.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A setting is invalid (names the field).
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// A call passed a command slice whose length is not the number of environments.
    #[error("{found} commands for {envs} environments")]
    CommandCount {
        /// Environments in the simulator.
        envs: usize,
        /// Commands passed.
        found: usize,
    },
    /// A checkpoint cannot hold the simulator's state, or was not taken from a simulator like
    /// this one.
    #[error("simulator snapshot: {0}")]
    Snapshot(String),
    /// A worker thread could not be started or panicked.
    #[error("worker thread: {0}")]
    Thread(String),
}
