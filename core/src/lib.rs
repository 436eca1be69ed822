//! Phantom's pure core: everything that decides what the robot does, with no I/O and no clock.
//!
//! Every entry point takes its time explicitly, so live runs, bag replay and the simulator drive
//! the same code and a replay is bit-identical to the run it replays.
