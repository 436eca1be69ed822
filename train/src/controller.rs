//! The Stage I product that Stage II freezes: the decoder (+ codebook), the action scale, and
//! the expert actions' support for the OOD metric. Saved as `controller.json` beside
//! `decoder.onnx`.
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::nn::Net;

/// Latent action space of a controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Gaussian latent (control-oriented VAE).
    Lpc,
    /// Vector-quantized latent (VQ-VAE).
    VqLpc,
}

impl Variant {
    /// The contract's variant.
    pub fn contract(self) -> phantom_policy::Variant {
        match self {
            Variant::Lpc => phantom_policy::Variant::Lpc,
            Variant::VqLpc => phantom_policy::Variant::VqLpc,
        }
    }
}

/// A frozen Stage I controller p(a | z) or p(a | z, a_prev).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Controller {
    /// LPC or VQ-LPC.
    pub variant: Variant,
    /// Decoder takes the previous raw action.
    pub conditioned: bool,
    /// Latent size M (LPC) or codeword size D (VQ-LPC).
    pub latent_dim: usize,
    /// Codebook `[K, D]` row-major (VQ-LPC).
    pub codebook: Vec<f32>,
    /// Decoder: latent (+ last raw action) → raw action.
    pub decoder: Net,
    /// (s_v, s_ω): physical = raw ⊙ scale.
    pub action_scale: [f32; 2],
    /// Expert actions (v, ω), physical units, subsampled: the OOD metric's support.
    pub expert_actions: Vec<[f32; 2]>,
    /// OOD threshold: the 99th percentile of the experts' own k-NN distance (scaled axes).
    pub ood_threshold: f32,
}

/// Neighbours used by the OOD metric.
pub use phantom_policy::action_support::OOD_K;

impl Controller {
    /// Number of codewords K (0 for LPC).
    pub fn codebook_size(&self) -> usize {
        self.codebook
            .len()
            .checked_div(self.latent_dim)
            .unwrap_or(0)
    }

    /// This controller as a conditioned one whose decoder ignores the last action (zero
    /// weights on it): the same actions, but a Stage II policy on it sees the last command too
    /// (the contract gives the last action to the policy exactly when the decoder is
    /// conditioned). Unchanged if already conditioned.
    pub fn with_policy_last_action(&self) -> Self {
        if self.conditioned {
            return self.clone();
        }
        Self {
            conditioned: true,
            decoder: self.decoder.with_ignored_inputs(2),
            ..self.clone()
        }
    }

    /// Raw action for latent `z` (LPC) and previous raw action `a_prev` (conditioned only).
    pub fn decode(&self, z: &[f32], a_prev: [f32; 2]) -> [f32; 2] {
        let mut x = z.to_vec();
        if self.conditioned {
            x.extend(a_prev);
        }
        let y = self.decoder.predict(&x, 1);
        [y[0], y[1]]
    }

    /// Raw action for codeword `k` (VQ-LPC).
    pub fn decode_code(&self, k: usize, a_prev: [f32; 2]) -> [f32; 2] {
        let d = self.latent_dim;
        let z = self.codebook[k * d..(k + 1) * d].to_vec();
        self.decode(&z, a_prev)
    }

    /// k-th nearest expert action's distance from `a` (physical units, axes divided by the
    /// action scale). `skip_self` leaves out one exact match (for the experts' own distances).
    pub fn knn_distance(&self, a: [f32; 2], skip_self: bool) -> f32 {
        knn_distance(&self.expert_actions, self.action_scale, a, skip_self)
    }

    /// True when a commanded action is outside the experts' support.
    pub fn is_ood(&self, a: [f32; 2]) -> bool {
        phantom_policy::action_support::beyond(self.knn_distance(a, false), self.ood_threshold)
    }

    /// Writes `controller.json`.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(
            path,
            serde_json::to_string(self).map_err(std::io::Error::other)?,
        )
    }

    /// Reads `controller.json`.
    pub fn load(path: &Path) -> std::io::Result<Self> {
        serde_json::from_str(&std::fs::read_to_string(path)?).map_err(std::io::Error::other)
    }
}

/// The OOD support shipped in a model folder (`ood_support.json`): the one measure the nodes,
/// `phantom eval` and Stage I share.
pub use phantom_policy::action_support::ActionSupport as Support;
pub use phantom_policy::action_support::{knn_distance, ood_threshold};

/// Writes `ood_support.json` from a controller.
pub fn write_support(c: &Controller, dir: &Path) -> std::io::Result<()> {
    let s = Support {
        action_scale: c.action_scale,
        expert_actions: c.expert_actions.clone(),
        threshold: c.ood_threshold,
    };
    s.save(dir).map_err(std::io::Error::other)
}
