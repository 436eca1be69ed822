//! The workstation's tools behind the `phantom` command line: bag replay with its report and
//! plots, the demo, the expert simulator, sysid, bag inspection, the robot doctor, and the
//! hand-over to `phantom-train`. They drive the same pipelines the robot runs
//! ([`phantom_pipelines`]) and speak DDS through the robot's package ([`phantom`]) where they
//! must (`doctor`, `replay --publish`); the robot's package itself compiles none of this.
pub mod bag_cmd;
pub mod demo_cmd;
pub mod demo_field;
pub mod doctor_cmd;
pub mod figures_cmd;
pub mod node_choice;
pub mod replay;
pub mod replay_cmd;
pub mod self_check;
pub mod sim;
pub mod sim_cmd;
pub mod sysid_cmd;
pub mod train_cmd;
