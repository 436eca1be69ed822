//! The candle backend's stand-in on a build without candle (an aarch64 target without
//! half-precision arithmetic, see train/Cargo.toml): [`crate::nn::Backend::available`] refuses
//! `--backend candle` before a network is put on it, so these are never called.
use crate::nn::Net;

/// Never built: no network runs on candle here.
#[derive(Debug, Clone)]
pub(crate) struct CandleTape;

const UNREACHABLE: &str = "candle backend in a build without candle (Backend::available)";

pub(crate) const AVAILABLE: bool = false;

pub(crate) fn predict(_net: &Net, _x: &[f32], _batch: usize) -> Vec<f32> {
    unreachable!("{UNREACHABLE}")
}

pub(crate) fn forward(_net: &Net, _x: &[f32], _batch: usize) -> (Vec<f32>, CandleTape) {
    unreachable!("{UNREACHABLE}")
}

pub(crate) fn backward(_net: &Net, _tape: &CandleTape, _dy: &[f32], _grad: &mut [f32]) -> Vec<f32> {
    unreachable!("{UNREACHABLE}")
}
