//! The ROS 2 package `phantom`: the glue between DDS and the pure core.
//!
//! Nodes are thin: [`ros_args`] reads the ROS command line, [`params`] turns params files and
//! `-p` overrides into the core's settings structs, and each executable wires subscriptions to
//! core calls and core outputs to publishers.
pub mod action_support;
pub mod dds;
pub mod diagnostics;
pub mod error_text;
pub mod field_node;
pub mod grid_policy_node;
pub mod install_layout;
pub mod memory;
pub mod model_params;
pub mod nmpc_expert_node;
pub mod node_common;
pub mod node_loop;
pub mod params;
pub mod pipeline;
pub mod record_node;
pub mod replay;
pub mod ros_args;
pub mod ros_params;
pub mod sim;
pub mod sim_cmd;
pub mod sysid_cmd;
pub mod twin_node;
pub mod waypoint_node;
