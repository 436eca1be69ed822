//! Phantom's pure core: everything that decides what the robot does, with no I/O and no clock.
//!
//! Every entry point takes its time explicitly, so live runs, bag replay and the simulator drive
//! the same code and a replay is bit-identical to the run it replays. Instants are nanoseconds
//! since the epoch of whatever clock the caller uses (ROS time live, the bag's time in replay,
//! the step counter in the simulator), as `u64` named `*_ns`; durations in settings are seconds,
//! named `*_s`.
pub mod error_text;
pub mod expert;
pub mod field_mission;
pub mod grid;
pub mod route;
pub mod row_change_route;
pub mod safety;
pub mod settings_error;
pub mod sysid;
pub mod time;
pub mod twin;
pub mod world;

pub use settings_error::SettingsError;
