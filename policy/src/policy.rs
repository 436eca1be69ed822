//! The policy: encoder + frozen decoder (LPC, VQ-LPC, conditioned or not) or a single file.
//!
//! One step, for the latent variants (z is the latent, a the raw action, s the action scale):
//! - LPC:    z = μ_enc(obs);                      a = dec(z [, a_prev / s])
//! - VQ-LPC: k = argmax_j logits_enc(obs)_j;      a = dec(codebook[k] [, a_prev / s])
//! - direct: a = π(obs)
//!
//! and the command is (v, ω) = a ⊙ s. `last_action` is given in physical units (what the node
//! last commanded) and divided by the scale, because the decoder was conditioned on its own raw
//! output in training. Deployment is deterministic: the Gaussian mean and the argmax, no sampling.

use std::path::Path;

use crate::contract::{check_pair, ModelContract, PolicyConfig, Role, Variant};
use crate::error::PolicyError;
use crate::keys::tensors;
use crate::runner::{Elem, ModelFile, Runner, TensorSpec};

/// One step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOutput {
    /// Commanded linear velocity, m/s (after the action scale).
    pub v_m_s: f32,
    /// Commanded angular velocity, rad/s (after the action scale).
    pub omega_rad_s: f32,
    /// The network's raw action, before the scale.
    pub raw_action: [f32; 2],
    /// VQ-LPC: the chosen codeword's index.
    pub code_index: Option<usize>,
}

// One Policy per node, built once: boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Kind {
    Latent { encoder: Runner, decoder: Runner },
    Direct { policy: Runner },
}

/// A loaded, contract-checked policy with reusable buffers.
#[derive(Debug)]
pub struct Policy {
    kind: Kind,
    variant: Variant,
    conditioned: bool,
    obs_dim: usize,
    action_scale: [f32; 2],
    control_rate_hz: f32,
    /// LPC: the mean latent; VQ-LPC: the chosen codeword; direct: empty.
    latent: Vec<f32>,
    /// VQ-LPC: the encoder's logits.
    logits: Vec<f32>,
    encoder_contract: Option<ModelContract>,
    decoder_contract: ModelContract,
}

fn contract_err(file: &ModelFile, source: crate::error::ContractError) -> PolicyError {
    PolicyError::Contract {
        path: file.path.clone(),
        source,
    }
}

fn f32_spec(name: &'static str, n: usize) -> TensorSpec {
    TensorSpec {
        name,
        elem: Elem::F32,
        shape: vec![1, n],
    }
}

fn first_non_finite(xs: &[f32]) -> Option<usize> {
    xs.iter().position(|v| !v.is_finite())
}

/// Reads what a model file states about itself (its `metadata_props`), without building it:
/// a node takes the settings its model was trained with from here.
pub fn read_contract(path: &Path) -> Result<ModelContract, PolicyError> {
    Ok(ModelFile::read(path)?.contract)
}

impl Policy {
    /// Loads an encoder and a decoder file and checks both against `config` and each other.
    pub fn load(
        encoder: &Path,
        decoder: &Path,
        config: &PolicyConfig,
    ) -> Result<Self, PolicyError> {
        Self::from_files(ModelFile::read(encoder)?, ModelFile::read(decoder)?, config)
    }

    /// As [`Policy::load`], from bytes (names are used in errors only).
    pub fn from_bytes(
        encoder: &[u8],
        decoder: &[u8],
        config: &PolicyConfig,
    ) -> Result<Self, PolicyError> {
        Self::from_files(
            ModelFile::from_bytes(encoder, Path::new("<encoder>"))?,
            ModelFile::from_bytes(decoder, Path::new("<decoder>"))?,
            config,
        )
    }

    /// Loads a single-file policy (`obs` → `actions`, variant `direct`).
    pub fn load_single(policy: &Path, config: &PolicyConfig) -> Result<Self, PolicyError> {
        Self::from_single_file(ModelFile::read(policy)?, config)
    }

    /// As [`Policy::load_single`], from bytes.
    pub fn from_single_bytes(policy: &[u8], config: &PolicyConfig) -> Result<Self, PolicyError> {
        Self::from_single_file(
            ModelFile::from_bytes(policy, Path::new("<policy>"))?,
            config,
        )
    }

    fn from_files(
        mut enc: ModelFile,
        mut dec: ModelFile,
        config: &PolicyConfig,
    ) -> Result<Self, PolicyError> {
        let (ec, dc) = (&enc.contract, &dec.contract);
        if ec.role != Role::Encoder {
            return Err(contract_err(
                &enc,
                crate::error::ContractError::WrongRole {
                    expected: Role::Encoder,
                    found: ec.role,
                },
            ));
        }
        config.check(ec).map_err(|e| contract_err(&enc, e))?;
        config.check(dc).map_err(|e| contract_err(&dec, e))?;
        check_pair(ec, dc).map_err(|e| contract_err(&dec, e))?;
        // Presence of these was checked when the contracts were parsed (role-required keys).
        let obs_dim = ec.obs_dim.unwrap_or(0);
        let m = ec.latent_dim.unwrap_or(0);
        let action_scale = dc.action_scale.unwrap_or([1.0, 1.0]);
        let variant = ec.variant;
        let conditioned = ec.conditioned;
        let control_rate_hz = ec.control_rate_hz;

        let (enc_out, dec_in_latent, dec_outputs, k) = match variant {
            Variant::VqLpc => {
                let k = ec.codebook_size.unwrap_or(0);
                (
                    f32_spec(tensors::LOGITS, k),
                    TensorSpec {
                        name: tensors::CODE_INDEX,
                        elem: Elem::I64,
                        shape: vec![1],
                    },
                    vec![f32_spec(tensors::ACTION, 2), f32_spec(tensors::CODEWORD, m)],
                    k,
                )
            }
            _ => (
                f32_spec(tensors::LATENT_MEAN, m),
                f32_spec(tensors::LATENT, m),
                vec![f32_spec(tensors::ACTION, 2)],
                0,
            ),
        };
        let encoder = Runner::build(&mut enc, &[f32_spec(tensors::OBS, obs_dim)], &[enc_out])?;
        let mut dec_inputs = vec![dec_in_latent];
        if conditioned {
            dec_inputs.push(f32_spec(tensors::LAST_ACTION, 2));
        }
        let decoder = Runner::build(&mut dec, &dec_inputs, &dec_outputs)?;
        Ok(Policy {
            kind: Kind::Latent { encoder, decoder },
            variant,
            conditioned,
            obs_dim,
            action_scale,
            control_rate_hz,
            latent: vec![0.0; m],
            logits: vec![0.0; k],
            encoder_contract: Some(enc.contract),
            decoder_contract: dec.contract,
        })
    }

    fn from_single_file(mut file: ModelFile, config: &PolicyConfig) -> Result<Self, PolicyError> {
        let c = &file.contract;
        if c.role != Role::Policy {
            return Err(contract_err(
                &file,
                crate::error::ContractError::WrongRole {
                    expected: Role::Policy,
                    found: c.role,
                },
            ));
        }
        config.check(c).map_err(|e| contract_err(&file, e))?;
        let obs_dim = c.obs_dim.unwrap_or(0);
        let (action_scale, control_rate_hz) = (c.action_scale, c.control_rate_hz);
        let policy = Runner::build(
            &mut file,
            &[f32_spec(tensors::OBS, obs_dim)],
            &[f32_spec(tensors::ACTIONS, 2)],
        )?;
        Ok(Policy {
            kind: Kind::Direct { policy },
            variant: Variant::Direct,
            conditioned: false,
            obs_dim,
            action_scale: action_scale.unwrap_or([1.0, 1.0]),
            control_rate_hz,
            latent: Vec::new(),
            logits: Vec::new(),
            encoder_contract: None,
            decoder_contract: file.contract,
        })
    }

    /// One control step. `obs` must have [`Policy::obs_dim`] values; `last_action` is the last
    /// commanded (v [m/s], ω [rad/s]), used by conditioned decoders only.
    pub fn step(
        &mut self,
        obs: &[f32],
        last_action: [f32; 2],
    ) -> Result<PolicyOutput, PolicyError> {
        if obs.len() != self.obs_dim {
            return Err(PolicyError::ObsLength {
                expected: self.obs_dim,
                found: obs.len(),
            });
        }
        if let Some(index) = first_non_finite(obs) {
            return Err(PolicyError::NonFinite {
                what: "observation",
                index,
            });
        }
        let mut raw = [0.0f32; 2];
        let mut code_index = None;
        match &mut self.kind {
            Kind::Direct { policy } => {
                policy.set_f32(tensors::OBS, obs)?;
                let out = policy.run()?;
                policy.read_f32(&out, 0, &mut raw)?;
            }
            Kind::Latent { encoder, decoder } => {
                encoder.set_f32(tensors::OBS, obs)?;
                let out = encoder.run()?;
                match self.variant {
                    Variant::VqLpc => {
                        encoder.read_f32(&out, 0, &mut self.logits)?;
                        if let Some(index) = first_non_finite(&self.logits) {
                            return Err(PolicyError::NonFinite {
                                what: "latent",
                                index,
                            });
                        }
                        // First maximum on ties, as ONNX ArgMax (select_last_index = 0).
                        let mut best = 0;
                        for (j, v) in self.logits.iter().enumerate() {
                            if *v > self.logits[best] {
                                best = j;
                            }
                        }
                        decoder.set_i64(tensors::CODE_INDEX, best as i64)?;
                        code_index = Some(best);
                    }
                    _ => {
                        encoder.read_f32(&out, 0, &mut self.latent)?;
                        if let Some(index) = first_non_finite(&self.latent) {
                            return Err(PolicyError::NonFinite {
                                what: "latent",
                                index,
                            });
                        }
                        decoder.set_f32(tensors::LATENT, &self.latent)?;
                    }
                }
                drop(out);
                if self.conditioned {
                    if let Some(index) = first_non_finite(&last_action) {
                        return Err(PolicyError::NonFinite {
                            what: "last_action",
                            index,
                        });
                    }
                    let [s_v, s_w] = self.action_scale;
                    // A zero scale would make the division meaningless; feed zero (the
                    // decoder's "standing still") rather than infinity.
                    let unscale = |x: f32, s: f32| if s != 0.0 { x / s } else { 0.0 };
                    let a_prev = [unscale(last_action[0], s_v), unscale(last_action[1], s_w)];
                    decoder.set_f32(tensors::LAST_ACTION, &a_prev)?;
                }
                let out = decoder.run()?;
                decoder.read_f32(&out, 0, &mut raw)?;
                if self.variant == Variant::VqLpc {
                    decoder.read_f32(&out, 1, &mut self.latent)?;
                }
            }
        }
        if let Some(index) = first_non_finite(&raw) {
            return Err(PolicyError::NonFinite {
                what: "action",
                index,
            });
        }
        Ok(PolicyOutput {
            v_m_s: raw[0] * self.action_scale[0],
            omega_rad_s: raw[1] * self.action_scale[1],
            raw_action: raw,
            code_index,
        })
    }

    /// The last step's latent: LPC mean, VQ-LPC codeword, empty for a direct policy.
    pub fn latent(&self) -> &[f32] {
        &self.latent
    }

    /// VQ-LPC: the last step's logits over the codewords; empty otherwise.
    pub fn logits(&self) -> &[f32] {
        &self.logits
    }

    /// Observation length the model takes.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Control rate the model was trained at (the node's cmd_vel rate), Hz.
    pub fn control_rate_hz(&self) -> f32 {
        self.control_rate_hz
    }

    /// (s_v, s_ω).
    pub fn action_scale(&self) -> [f32; 2] {
        self.action_scale
    }

    /// The latent action space.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// Whether the decoder takes the last action.
    pub fn conditioned(&self) -> bool {
        self.conditioned
    }

    /// The encoder's contract (none for a single-file policy).
    pub fn encoder_contract(&self) -> Option<&ModelContract> {
        self.encoder_contract.as_ref()
    }

    /// The decoder's contract (the single file's, for a direct policy).
    pub fn decoder_contract(&self) -> &ModelContract {
        &self.decoder_contract
    }
}
