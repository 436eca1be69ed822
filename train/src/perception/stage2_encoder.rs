//! Phantom and VQ-Phantom (thesis §3.3): Stage II's encoder on the pre-trained row-perception
//! backbone ([`RowCnn`], `phantom train perception`) instead of an MLP on the raw grid
//! (LPC-Occupancy).
//!
//! The backbone is `grid → conv trunk → f = relu(W₁·flatten + b₁) (64) → row geometry`. Stage II
//! drops its geometry output and puts the policy head on what is kept:
//!
//! - **frozen** (`--backbone-mode frozen`): trunk and W₁ fixed. PPO sees the 64 features `f`,
//!   computed once per observation with no backward, so the update runs over a 64-wide input
//!   instead of the grid's 1,728; actor and critic are tanh MLPs `[64, h, h, out]`.
//! - **fine-tuned** (`--backbone-mode fine-tune`): the convolutions fixed, W₁ trained. PPO sees
//!   the trunk's flattened output; actor and critic are ReLU MLPs `[trunk, 64, h, out]` whose
//!   first layer starts as W₁, so at the first iteration both see the backbone's features.
//!   Their input normalisation stays the identity: normalising would change what W₁ reads.
//!
//! The convolutions stay frozen in both: they carry what the real scans taught (the real scans
//! are not in the twin), and a backward through them on every minibatch would cost more than the
//! rest of the update.
//!
//! Export ([`super::symmetric_export`]) runs the trunk, the kept layer and the policy head on the
//! grid and its mirror, so the exported policy is mirror-symmetric by construction.
use std::path::{Path, PathBuf};

use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::cnn::RowCnn;
use crate::conv::ConvShapeError;
use crate::nn::{Act, Net};
use phantom_policy::{Activation, Dense, Mlp};

/// How Stage II uses the backbone.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum BackboneMode {
    /// Trunk and hidden layer fixed; PPO trains a head on the 64 features.
    Frozen,
    /// Trunk fixed; the hidden layer starts the actor's and the critic's first layer.
    FineTune,
}

/// `phantom train stage2`'s backbone options.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct BackboneArgs {
    /// Pre-trained row CNN (`phantom train perception --out DIR` writes `DIR/row_cnn.json`):
    /// Stage II's encoder starts from it (Phantom with an LPC controller, VQ-Phantom with a
    /// VQ-LPC one) and is exported mirror-symmetric. Omitted: an MLP on the grid
    /// (LPC-Occupancy).
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    /// `frozen`: the backbone fixed, its features computed once per observation; `fine-tune`:
    /// its hidden layer trained by PPO (the convolutions fixed).
    #[arg(long, value_enum, default_value = "frozen")]
    pub backbone_mode: Option<BackboneMode>,
}

/// Why a backbone cannot be Stage II's encoder.
#[derive(Debug, thiserror::Error)]
pub enum BackboneError {
    /// The file could not be read.
    #[error("--backbone {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a row CNN.
    #[error("--backbone {path}: not a row CNN (row_cnn.json): {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// Its layers do not fit its own input.
    #[error("--backbone {path}: {source}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// Why.
        source: ConvShapeError,
    },
    /// Its head is not `[trunk out, hidden, ...]`.
    #[error("--backbone {path}: head {sizes:?} does not start at the trunk's {trunk_out} outputs with a hidden layer")]
    Head {
        /// The file.
        path: PathBuf,
        /// The head's widths.
        sizes: Vec<usize>,
        /// The trunk's output width.
        trunk_out: usize,
    },
    /// The task's observation is not the grid it was trained on.
    #[error("--backbone reads a {backbone}-float grid; the task's observation is {obs} floats with a {grid}-float grid (a conditioned decoder or --policy-last-action adds inputs the backbone does not read)")]
    Observation {
        /// The backbone's input length.
        backbone: usize,
        /// The observation's length.
        obs: usize,
        /// Its grid part's length.
        grid: usize,
    },
}

/// The backbone as Stage II uses it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage2Backbone {
    /// The pre-trained network (trunk, hidden layer, geometry output).
    pub cnn: RowCnn,
    /// Frozen or fine-tuned.
    pub mode: BackboneMode,
}

impl BackboneArgs {
    /// The backbone, when `--backbone` is given, checked against the task's observation
    /// (`obs_dim` floats, of which the first `grid_len` are the grid).
    pub fn load(
        &self,
        obs_dim: usize,
        grid_len: usize,
    ) -> Result<Option<Stage2Backbone>, BackboneError> {
        let Some(path) = &self.backbone else {
            return Ok(None);
        };
        let b = Stage2Backbone::load(path, self.backbone_mode.unwrap_or(BackboneMode::Frozen))?;
        let want = b.cnn.trunk.in_len();
        if obs_dim != want || grid_len != want {
            return Err(BackboneError::Observation {
                backbone: want,
                obs: obs_dim,
                grid: grid_len,
            });
        }
        Ok(Some(b))
    }
}

impl Stage2Backbone {
    /// Reads `row_cnn.json` and checks its shapes.
    pub fn load(path: &Path, mode: BackboneMode) -> Result<Self, BackboneError> {
        let bytes = std::fs::read(path).map_err(|source| BackboneError::Read {
            path: path.to_owned(),
            source,
        })?;
        let cnn: RowCnn =
            serde_json::from_slice(&bytes).map_err(|source| BackboneError::Parse {
                path: path.to_owned(),
                source,
            })?;
        Self::new(cnn, mode).map_err(|e| match e {
            BackboneError::Shape { source, .. } => BackboneError::Shape {
                path: path.to_owned(),
                source,
            },
            BackboneError::Head {
                sizes, trunk_out, ..
            } => BackboneError::Head {
                path: path.to_owned(),
                sizes,
                trunk_out,
            },
            other => other,
        })
    }

    /// A backbone from a network in memory.
    pub fn new(cnn: RowCnn, mode: BackboneMode) -> Result<Self, BackboneError> {
        cnn.trunk
            .validate()
            .map_err(|source| BackboneError::Shape {
                path: PathBuf::new(),
                source,
            })?;
        let sizes = &cnn.head.sizes;
        let trunk_out = cnn.trunk.out_len();
        let params: usize = sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        if sizes.len() < 3 || sizes[0] != trunk_out || params != cnn.head.params.len() {
            return Err(BackboneError::Head {
                path: PathBuf::new(),
                sizes: sizes.clone(),
                trunk_out,
            });
        }
        Ok(Self { cnn, mode })
    }

    /// Width of the backbone's hidden layer (its features).
    pub fn hidden(&self) -> usize {
        self.cnn.head.sizes[1]
    }

    /// Width of what PPO's networks read: the features (frozen) or the trunk's output
    /// (fine-tuned).
    pub fn feature_dim(&self) -> usize {
        match self.mode {
            BackboneMode::Frozen => self.hidden(),
            BackboneMode::FineTune => self.cnn.trunk.out_len(),
        }
    }

    /// The kept hidden layer W₁, b₁.
    pub fn hidden_layer(&self) -> Dense {
        let (i, o) = (self.cnn.head.sizes[0], self.hidden());
        Dense {
            in_dim: i,
            out_dim: o,
            weight: self.cnn.head.params[..i * o].to_vec(),
            bias: self.cnn.head.params[i * o..i * o + o].to_vec(),
        }
    }

    /// What PPO's networks read for `rows` grid observations `[rows, grid]`: no tape, no
    /// backward (the frozen part is computed once per observation).
    pub fn features(&self, grid: &[f32], rows: usize) -> Vec<f32> {
        let trunk = self.cnn.trunk.predict(grid, rows);
        match self.mode {
            BackboneMode::FineTune => trunk,
            BackboneMode::Frozen => {
                let layer = self.hidden_layer();
                let one = Net {
                    sizes: vec![layer.in_dim, layer.out_dim],
                    act: Act::Relu,
                    params: self.cnn.head.params[..layer.in_dim * layer.out_dim + layer.out_dim]
                        .to_vec(),
                    backend: crate::nn::Backend::Native,
                };
                let mut f = one.predict(&trunk, rows);
                f.iter_mut().for_each(|v| *v = v.max(0.0));
                f
            }
        }
    }

    /// A fresh network for PPO (`out` outputs, last layer scaled by `last_gain`, hidden width
    /// `hidden`): `[64, h, h, out]` tanh on the frozen features, or `[trunk, 64, h, out]` ReLU
    /// whose first layer is the backbone's hidden layer.
    pub fn network(&self, hidden: usize, out: usize, last_gain: f32, rng: &mut Pcg64) -> Net {
        match self.mode {
            BackboneMode::Frozen => Net::new(
                &[self.feature_dim(), hidden, hidden, out],
                Act::Tanh,
                last_gain,
                rng,
            ),
            BackboneMode::FineTune => {
                let mut net = Net::new(
                    &[self.feature_dim(), self.hidden(), hidden, out],
                    Act::Relu,
                    last_gain,
                    rng,
                );
                let l = self.hidden_layer();
                let n = l.in_dim * l.out_dim;
                net.params[..n].copy_from_slice(&l.weight);
                net.params[n..n + l.out_dim].copy_from_slice(&l.bias);
                net
            }
        }
    }

    /// Whether PPO's input normalisation must stay the identity (the fine-tuned first layer
    /// reads the trunk as the backbone did).
    pub fn identity_norm(&self) -> bool {
        self.mode == BackboneMode::FineTune
    }

    /// The layers between the trunk's flattened output and the policy's output, for export:
    /// (the hidden layer with its ReLU, when frozen) then `actor` (normalisation baked).
    pub fn head_after_trunk(&self, actor: &Net) -> Vec<(Dense, Option<Activation>)> {
        let mut out = Vec::new();
        if self.mode == BackboneMode::Frozen {
            out.push((self.hidden_layer(), Some(Activation::Relu)));
        }
        let mlp: Mlp = actor.to_mlp();
        let n = mlp.layers.len();
        for (i, l) in mlp.layers.into_iter().enumerate() {
            out.push((l, (i + 1 < n).then_some(mlp.activation)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn backbone(mode: BackboneMode) -> Stage2Backbone {
        let mut rng = Pcg64::seed_from_u64(5);
        Stage2Backbone::new(RowCnn::new([2, 8, 8], &mut rng).expect("fits"), mode).expect("ok")
    }

    #[test]
    fn the_frozen_features_are_the_backbones_hidden_layer() {
        let b = backbone(BackboneMode::Frozen);
        let mut rng = Pcg64::seed_from_u64(1);
        let x: Vec<f32> = (0..3 * 128).map(|_| rng.random_range(0.0..1.0)).collect();
        let f = b.features(&x, 3);
        assert_eq!(f.len(), 3 * 64);
        let trunk = b.cnn.trunk.predict(&x, 3);
        let l = b.hidden_layer();
        let mut y = Vec::new();
        l.forward(&trunk[128..256], &mut y);
        for (a, w) in f[64..128].iter().zip(&y) {
            assert!((a - w.max(0.0)).abs() < 1e-5, "{a} vs {w}");
        }
        assert!(f.iter().any(|v| *v > 0.0) && f.iter().all(|v| *v >= 0.0));
    }

    #[test]
    fn a_fine_tuned_network_starts_from_the_backbones_features() {
        let b = backbone(BackboneMode::FineTune);
        let mut rng = Pcg64::seed_from_u64(2);
        let net = b.network(16, 4, 0.01, &mut rng);
        assert_eq!(net.sizes, [b.cnn.trunk.out_len(), 64, 16, 4]);
        let x: Vec<f32> = (0..128).map(|_| rng.random_range(0.0..1.0)).collect();
        let trunk = b.features(&x, 1);
        let frozen = Stage2Backbone {
            mode: BackboneMode::Frozen,
            ..b.clone()
        };
        // The first layer's ReLU output equals the frozen features.
        let first = Net {
            sizes: net.sizes[..2].to_vec(),
            act: Act::Relu,
            params: net.params[..trunk.len() * 64 + 64].to_vec(),
            backend: crate::nn::Backend::Native,
        };
        let h: Vec<f32> = first
            .predict(&trunk, 1)
            .iter()
            .map(|v| v.max(0.0))
            .collect();
        assert_eq!(h, frozen.features(&x, 1));
    }

    #[test]
    fn a_backbone_on_another_observation_is_refused() {
        let dir = tempfile::tempdir().expect("tmp");
        let p = dir.path().join("row_cnn.json");
        let b = backbone(BackboneMode::Frozen);
        std::fs::write(&p, serde_json::to_string(&b.cnn).expect("json")).expect("write");
        let args = BackboneArgs {
            backbone: Some(p.clone()),
            backbone_mode: Some(BackboneMode::Frozen),
        };
        assert!(args.load(128, 128).expect("fits").is_some());
        let err = args.load(130, 128).expect_err("extra inputs");
        assert!(
            matches!(err, BackboneError::Observation { obs: 130, .. }),
            "{err}"
        );
        std::fs::write(&p, "{}").expect("write");
        assert!(matches!(
            args.load(128, 128),
            Err(BackboneError::Parse { .. })
        ));
        let none = BackboneArgs::default();
        assert!(none.load(5, 0).expect("no backbone").is_none());
    }
}
