//! Models with known (seeded random) weights for tests and benchmarks, and the plain-Rust
//! reference pipeline they are checked against.

use crate::contract::{GridGeometry, ModelContract, PolicyConfig, Role, Variant};
use crate::export;
use crate::mlp::{Activation, Dense, Mlp, SplitMix64};
use crate::observation::ObservationSpec;
use crate::task::Task;

/// Network sizes of a fixture.
#[derive(Debug, Clone, PartialEq)]
pub struct FixtureSizes {
    /// Grid geometry (the observation is the flattened grid, + last action when conditioned).
    pub grid: GridGeometry,
    /// Encoder hidden widths.
    pub encoder_hidden: Vec<usize>,
    /// Latent size M (LPC) / codeword size D (VQ-LPC).
    pub latent_dim: usize,
    /// Codewords K (VQ-LPC).
    pub codebook_size: usize,
    /// Decoder hidden widths.
    pub decoder_hidden: Vec<usize>,
}

impl FixtureSizes {
    /// Small enough for debug-build tests: 2×8×8 grid, 32-32 MLPs, latent 4, 8 codewords.
    pub fn small() -> Self {
        FixtureSizes {
            grid: GridGeometry {
                resolution_m: 0.1,
                cells_x: 8,
                cells_y: 8,
                channels: 2,
            },
            encoder_hidden: vec![32, 32],
            latent_dim: 4,
            codebook_size: 8,
            decoder_hidden: vec![32, 32],
        }
    }

    /// The deployment size the benchmark uses: 3×64×64 grid → 256-256 → latent 8 (16 codewords);
    /// decoder 8 (+2) → 128-128 → 2.
    pub fn realistic() -> Self {
        FixtureSizes {
            grid: GridGeometry {
                resolution_m: 0.05,
                cells_x: 64,
                cells_y: 64,
                channels: 3,
            },
            encoder_hidden: vec![256, 256],
            latent_dim: 8,
            codebook_size: 16,
            decoder_hidden: vec![128, 128],
        }
    }
}

/// A model pair (or single file) with its weights, files and the config that accepts it.
#[derive(Debug, Clone)]
pub struct Fixture {
    /// Variant.
    pub variant: Variant,
    /// Conditioned decoder.
    pub conditioned: bool,
    /// Encoder (or single-file policy) weights.
    pub encoder: Mlp,
    /// Decoder weights (empty MLP for direct).
    pub decoder: Mlp,
    /// VQ-LPC codebook `[K, D]`.
    pub codebook: Vec<f32>,
    /// The action scale written into the files.
    pub action_scale: [f32; 2],
    /// A node configuration the files satisfy.
    pub config: PolicyConfig,
    /// Encoder contract (single file's, for direct).
    pub encoder_contract: ModelContract,
    /// Decoder contract (unused for direct).
    pub decoder_contract: ModelContract,
}

impl Fixture {
    /// Builds an under-canopy fixture with weights from `seed`.
    pub fn new(variant: Variant, conditioned: bool, sizes: &FixtureSizes, seed: u64) -> Self {
        Self::for_task(Task::UNDER_CANOPY, variant, conditioned, sizes, seed)
    }

    /// Builds a fixture for a grid task (`UnderCanopy` or `RowChange`, whose observation also
    /// carries the goal hint) with weights from `seed`.
    pub fn for_task(
        task: Task,
        variant: Variant,
        conditioned: bool,
        sizes: &FixtureSizes,
        seed: u64,
    ) -> Self {
        let grid = sizes.grid;
        // Conditioned variants' encoders see the last action too (thesis 2.3: "in case of
        // state-dependent controller also the last action").
        let obs = ObservationSpec::new(task, &grid, conditioned);
        let (obs_dim, obs_layout, obs_units) = (obs.len, obs.layout, obs.units);
        let action_scale = [1.0, 1.5];
        let control_rate_hz = 10.0;
        let m = sizes.latent_dim;
        let k = sizes.codebook_size;
        let mut enc_sizes = vec![obs_dim];
        enc_sizes.extend(&sizes.encoder_hidden);
        let mut dec_sizes = vec![m + if conditioned { 2 } else { 0 }];
        dec_sizes.extend(&sizes.decoder_hidden);
        dec_sizes.push(2);
        let (encoder, decoder) = match variant {
            Variant::Direct => {
                enc_sizes.push(2);
                (
                    Mlp::random(&enc_sizes, Activation::Elu { alpha: 1.0 }, seed),
                    Mlp {
                        layers: vec![],
                        activation: Activation::Relu,
                    },
                )
            }
            Variant::Lpc => {
                enc_sizes.push(m);
                (
                    Mlp::random(&enc_sizes, Activation::Elu { alpha: 1.0 }, seed),
                    Mlp::random(&dec_sizes, Activation::Tanh, seed + 1),
                )
            }
            Variant::VqLpc => {
                enc_sizes.push(k);
                (
                    Mlp::random(&enc_sizes, Activation::Relu, seed),
                    Mlp::random(&dec_sizes, Activation::Tanh, seed + 1),
                )
            }
        };
        let mut rng = SplitMix64::new(seed + 2);
        let codebook = if variant == Variant::VqLpc {
            (0..k * m).map(|_| rng.uniform(-1.0, 1.0)).collect()
        } else {
            vec![]
        };
        let encoder_contract = ModelContract {
            role: if variant == Variant::Direct {
                Role::Policy
            } else {
                Role::Encoder
            },
            variant,
            conditioned,
            task: Some(task),
            obs_dim: Some(obs_dim),
            obs_layout: Some(obs_layout.clone()),
            obs_units: Some(obs_units.clone()),
            latent_dim: (variant != Variant::Direct).then_some(m),
            codebook_size: (variant == Variant::VqLpc).then_some(k),
            action_scale: (variant == Variant::Direct).then_some(action_scale),
            control_rate_hz,
            grid: Some(grid),
            grid_frame: None,
        };
        let decoder_contract = ModelContract {
            role: Role::Decoder,
            variant,
            conditioned,
            task: None,
            obs_dim: None,
            obs_layout: None,
            obs_units: None,
            latent_dim: Some(m),
            codebook_size: (variant == Variant::VqLpc).then_some(k),
            action_scale: Some(action_scale),
            control_rate_hz,
            grid: None,
            grid_frame: None,
        };
        let config = PolicyConfig {
            task,
            variant,
            conditioned,
            obs_dim,
            obs_layout,
            obs_units,
            grid: Some(grid),
            grid_frame: None,
            control_rate_hz: Some(control_rate_hz),
            action_scale: None,
        };
        Fixture {
            variant,
            conditioned,
            encoder,
            decoder,
            codebook,
            action_scale,
            config,
            encoder_contract,
            decoder_contract,
        }
    }

    /// A known linear waypoint controller as an LPC pair: the encoder's latent is the
    /// waypoint in the robot frame (x forward, y left, m), the decoder commands v = 0.6·x and
    /// ω = 2.5·y, at 10 Hz. A waypoint node's behaviour with it is decided by the node's
    /// plumbing (frames, route progress, safety), not by training.
    pub fn waypoint_linear() -> Self {
        let linear = |w: [f32; 4]| Mlp {
            layers: vec![Dense {
                in_dim: 2,
                out_dim: 2,
                weight: w.to_vec(),
                bias: vec![0.0, 0.0],
            }],
            activation: Activation::Relu,
        };
        let obs = ObservationSpec::new(Task::WAYPOINT, &GridGeometry::NONE, false);
        let encoder_contract = ModelContract {
            role: Role::Encoder,
            variant: Variant::Lpc,
            conditioned: false,
            task: Some(Task::WAYPOINT),
            obs_dim: Some(obs.len),
            obs_layout: Some(obs.layout.clone()),
            obs_units: Some(obs.units.clone()),
            latent_dim: Some(2),
            codebook_size: None,
            action_scale: None,
            control_rate_hz: 10.0,
            grid: None,
            grid_frame: None,
        };
        let decoder_contract = ModelContract {
            role: Role::Decoder,
            task: None,
            obs_dim: None,
            obs_layout: None,
            obs_units: None,
            action_scale: Some([1.0, 1.0]),
            ..encoder_contract.clone()
        };
        Self {
            variant: Variant::Lpc,
            conditioned: false,
            encoder: linear([1.0, 0.0, 0.0, 1.0]),
            decoder: linear([0.6, 0.0, 0.0, 2.5]),
            codebook: Vec::new(),
            action_scale: [1.0, 1.0],
            config: PolicyConfig::waypoint(Variant::Lpc, false),
            encoder_contract,
            decoder_contract,
        }
    }

    /// The encoder (or single-file policy) as ONNX bytes.
    pub fn encoder_bytes(&self) -> Vec<u8> {
        let model = match self.variant {
            Variant::Direct => export::direct_policy(&self.encoder, &self.encoder_contract),
            _ => export::encoder(&self.encoder, &self.encoder_contract),
        };
        export::to_bytes(&model)
    }

    /// The decoder as ONNX bytes (empty for direct).
    pub fn decoder_bytes(&self) -> Vec<u8> {
        if self.variant == Variant::Direct {
            return Vec::new();
        }
        let cb = (self.variant == Variant::VqLpc).then_some(self.codebook.as_slice());
        export::to_bytes(&export::decoder(&self.decoder, cb, &self.decoder_contract))
    }

    /// Reference step in plain Rust: ((v, ω), latent, code index).
    pub fn reference_step(
        &self,
        obs: &[f32],
        last_action: [f32; 2],
    ) -> ([f32; 2], Vec<f32>, Option<usize>) {
        let s = self.action_scale;
        let (raw, latent, idx) = match self.variant {
            Variant::Direct => (self.encoder.forward(obs), vec![], None),
            Variant::Lpc | Variant::VqLpc => {
                let head = self.encoder.forward(obs);
                let (z, idx) = if self.variant == Variant::VqLpc {
                    let mut best = 0;
                    for (j, v) in head.iter().enumerate() {
                        if *v > head[best] {
                            best = j;
                        }
                    }
                    let d = self.decoder_contract.latent_dim.unwrap_or(0);
                    (self.codebook[best * d..(best + 1) * d].to_vec(), Some(best))
                } else {
                    (head, None)
                };
                let mut x = z.clone();
                if self.conditioned {
                    x.push(last_action[0] / s[0]);
                    x.push(last_action[1] / s[1]);
                }
                (self.decoder.forward(&x), z, idx)
            }
        };
        ([raw[0] * s[0], raw[1] * s[1]], latent, idx)
    }
}

/// A random observation: grid cells in [0, 1), the trailing last action in ±1.
pub fn random_obs(rng: &mut SplitMix64, config: &PolicyConfig) -> Vec<f32> {
    let grid_len = config.grid.map_or(0, |g| g.len());
    (0..config.obs_dim)
        .map(|i| {
            if i < grid_len {
                rng.uniform(0.0, 1.0)
            } else {
                rng.uniform(-1.0, 1.0)
            }
        })
        .collect()
}
