//! Phantom's learning pipeline: the twin with the thesis' domain randomization
//! ([`tasks::RandomizedTwin`], the one robot both stages drive), and on it, one file per
//! algorithm: [`dataset`] (demonstration bags), [`stage1`] (LPC / VQ-LPC, losses (1) and (2);
//! [`stage1::twin`] its rollouts in the twin), [`ppo`] (Stage II and the direct baseline),
//! [`tasks`] (the three tasks in the twin with their sparse rewards), [`eval`] (success and OOD
//! rate through the deployed runtime), [`export`] (ONNX + contract), on the networks of [`nn`];
//! [`perception`] (labelled scans, the row-perception measure and its baselines).
pub mod controller;
pub mod conv;
pub mod dataset;
mod error;
pub mod eval;
pub mod export;
pub mod nn;
pub mod perception;
// Candle where it builds (see train/Cargo.toml); elsewhere a stand-in that `--backend candle`
// never reaches (`nn::Backend::available` refuses it first).
#[cfg(any(not(target_arch = "aarch64"), target_feature = "fp16"))]
mod nn_candle;
#[cfg(not(any(not(target_arch = "aarch64"), target_feature = "fp16")))]
#[path = "nn_candle_unavailable.rs"]
mod nn_candle;
pub mod ppo;
mod resume;
pub mod stage1;
pub mod tasks;
pub mod twin_draws;
pub mod twin_file;

pub use error::SimError;
