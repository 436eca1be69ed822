//! Offline evaluation by bag replay: a recorded run goes through the same
//! [`GridPolicyPipeline`](phantom_pipelines::grid_policy::GridPolicyPipeline) the live node runs,
//! with bag time as the clock, and what it would have done is written to a bag and a report.
//!
//! - [`schedule`]: when the pipeline ticks (the recorded node's own tick times when the bag has
//!   them, else a fixed grid at the model's control rate).
//! - [`engine`]: reads the bag in log-time order, feeds the pipeline, writes the output bag.
//! - [`report`]: agreement with the recorded commands, histograms, gaps, staleness, and how
//!   many replayed commands are off the recording.
//! - [`off_recording`]: that share (nearest recorded command, k = 1; not the models' OOD
//!   measure).
//! - [`plots`]: the report's PNGs and `report.html`.
//! - [`twin`]: `--node twin`, the twin's odometry and IMU again from its commands and ticks.
//! - [`record`]: `--node record`, the recorder's bag again from its inputs.
//! - [`publish`]: `--publish`, the bag back on ROS 2 with `/clock`, like `ros2 bag play`.
pub mod engine;
pub mod off_recording;
pub mod plots;
pub mod publish;
pub mod record;
pub mod report;
pub mod schedule;
pub mod twin;
