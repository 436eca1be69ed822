//! The ROS 2 package `phantom`: the robot's nodes, the glue between DDS and the pipelines.
//!
//! Nodes are thin: [`ros_args`] reads the ROS command line, [`params`] turns params files and
//! `-p` overrides into the core's settings structs, [`node_loop`] serves a pipeline
//! ([`phantom_pipelines`]) over DDS, and each executable wires subscriptions to pipeline calls
//! and pipeline outputs to publishers. The package compiles no plotting, no report, no
//! simulator and no training: those are the workstation's (`phantom_tools`, `phantom_train`).
pub mod dds;
pub mod demo_format;
pub mod diagnostics;
pub mod error_text;
pub mod executables;
pub mod field_node;
pub mod grid_policy_node;
pub mod grid_served;
pub mod install_layout;
pub mod lifecycle;
pub mod lifecycle_server;
pub mod lifecycle_slot;
pub mod memory;
pub mod model_params;
pub mod nmpc_expert_node;
pub mod node_common;
pub mod node_loop;
pub mod params;
pub mod record_node;
pub mod ros_args;
pub mod ros_params;
pub mod twin_node;
pub mod waypoint_node;
