//! The onboard pipelines: pure glue from decoded messages to commands, shared by the live
//! nodes, bag replay and tests. No DDS, no files, no clock: every call takes the time.
pub mod grid_policy;
pub mod waypoint_policy;
