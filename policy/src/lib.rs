//! Phantom's policy runtime: the exported perception encoder and the frozen Stage I decoder
//! (or a single-file policy) run with `tract-onnx`, behind a contract check.
//!
//! **Why a crate of its own.** `tract-onnx` pulls in tract-core, tract-linalg (with its
//! assembly kernels), tract-hir and the ONNX protobuf types: minutes of build on this machine.
//! `phantom_core` (grid, safety filter, NMPC) must stay light and fast to build and test, and
//! most of the workspace never runs a network; only the nodes and training export depend on this
//! crate.
//!
//! **What a step computes** (deterministic deployment of the thesis' Stage II policy):
//! LPC: z = μ(obs), a = dec(z [, a_prev]); VQ-LPC: k = argmax logits(obs), z = codebook[k],
//! a = dec(z [, a_prev]); direct: a = π(obs); then (v, ω) = a ⊙ s with s the model's action
//! scale. See [`Policy::step`].
//!
//! **The contract.** Each file states what it is in `metadata_props` ([`keys`] lists the keys and
//! tensor names); [`Policy::load`] checks both files against the node's [`PolicyConfig`] and
//! against each other before building anything, and refuses a mismatch with
//! [`ContractError::Mismatch`] naming the field, the model's value and the configured value.
//!
//! **Writing models.** [`export`] builds ONNX MLP graphs with given weights and the contract;
//! the tests, benchmarks and training export use it. [`Mlp::forward`] is the plain-Rust
//! reference forward pass.

pub mod action_support;
pub mod command_path;
pub mod contract;
pub mod error;
pub mod export;
pub mod fixtures;
pub mod keys;
pub mod mirror;
pub mod mlp;
pub mod observation;
mod policy;
mod runner;
pub mod task;

pub use command_path::{CommandPath, CommandTick};
pub use contract::{
    check_pair, GridFrame, GridGeometry, ModelContract, PolicyConfig, Role, Variant,
};
pub use error::{ContractError, PolicyError};
pub use mlp::{Activation, Dense, Mlp, SplitMix64};
pub use observation::{ObservationBuilder, ObservationSpec};
pub use policy::{read_contract, Policy, PolicyOutput};
pub use task::{NodeKind, ObservationPart, RouteSource, Task, TaskSpec};
