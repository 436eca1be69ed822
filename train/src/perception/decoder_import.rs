//! A frozen Stage I controller read back from a model folder (`decoder.onnx` +
//! `ood_support.json`), for a Stage II run on the very decoder a bundled model drives.
//!
//! Why: Phantom and VQ-Phantom must sit on the decoders LPC-Occupancy (`models/under_canopy`)
//! and `models/under_canopy_vq` were trained on, so that the measures compare encoders and
//! nothing else. Their Stage I folders (`controller.json`) are not bundled, and re-running the
//! Stage I recipe today gives another decoder (the demonstrations' simulator has changed since),
//! while the decoder files are bundled byte for byte. `phantom_policy::export::decoder` writes a
//! decoder as `Gather(codebook)` (VQ-LPC) → (`Gemm`, activation)… → `Gemm`; this reads that
//! graph back into a [`Controller`]: the same weights, so the same actions.
use std::path::{Path, PathBuf};

use phantom_policy::keys::tensors;
use phantom_policy::{ModelContract, Variant as ContractVariant};
use tract_onnx::pb;
use tract_onnx::prelude::Framework as _;

use crate::controller::{Controller, Support, Variant};
use crate::nn::{Act, Backend, Net};

/// Why a model folder's decoder cannot be read back.
#[derive(Debug, thiserror::Error)]
pub enum DecoderImportError {
    /// The ONNX file could not be read or parsed.
    #[error("{path}: {reason}")]
    Onnx {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Its contract is missing or is not a decoder's.
    #[error("{path}: {reason}")]
    Contract {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The graph is not the decoder export's shape.
    #[error("{path}: not a Phantom decoder graph: {reason}")]
    Graph {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// `ood_support.json` is missing or invalid.
    #[error("{dir}: ood_support.json: {reason}")]
    Support {
        /// The folder.
        dir: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The controller of `dir`: its `controller.json` (a Stage I folder) when present, else read
/// back from its `decoder.onnx` and `ood_support.json` (a model folder).
pub fn load_controller(dir: &Path) -> anyhow::Result<Controller> {
    let json = dir.join("controller.json");
    if json.exists() {
        return Ok(Controller::load(&json)?);
    }
    Ok(from_model_dir(dir)?)
}

fn f32s(t: &pb::TensorProto) -> Vec<f32> {
    if !t.float_data.is_empty() {
        return t.float_data.clone();
    }
    t.raw_data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Reads a model folder's decoder back into a controller.
pub fn from_model_dir(dir: &Path) -> Result<Controller, DecoderImportError> {
    let path = dir.join("decoder.onnx");
    let onnx = |reason: String| DecoderImportError::Onnx {
        path: path.clone(),
        reason,
    };
    let graph_err = |reason: &str| DecoderImportError::Graph {
        path: path.clone(),
        reason: reason.to_string(),
    };
    let model = tract_onnx::onnx()
        .proto_model_for_path(&path)
        .map_err(|e| onnx(e.to_string()))?;
    let meta = model
        .metadata_props
        .iter()
        .map(|p| (p.key.as_str(), p.value.as_str()));
    let contract =
        ModelContract::from_metadata(meta).map_err(|e| DecoderImportError::Contract {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    let graph = model.graph.as_ref().ok_or_else(|| graph_err("no graph"))?;
    let init = |name: &str| graph.initializer.iter().find(|t| t.name == name);
    let (mut sizes, mut params, mut act) = (Vec::new(), Vec::new(), None);
    for node in &graph.node {
        match node.op_type.as_str() {
            "Gemm" => {
                let (w, b) = match node.input.as_slice() {
                    [_, w, b] => (init(w), init(b)),
                    _ => (None, None),
                };
                let (Some(w), Some(b)) = (w, b) else {
                    return Err(graph_err("a Gemm without weight and bias initializers"));
                };
                let [o, i] = w.dims[..] else {
                    return Err(graph_err("a Gemm weight not [out, in]"));
                };
                let (o, i) = (o as usize, i as usize);
                match sizes.last() {
                    None => sizes.push(i),
                    Some(&prev) if prev == i => {}
                    Some(_) => return Err(graph_err("consecutive Gemms of mismatched widths")),
                }
                sizes.push(o);
                let (w, b) = (f32s(w), f32s(b));
                if w.len() != o * i || b.len() != o {
                    return Err(graph_err("a Gemm's initializers are not its shape's size"));
                }
                params.extend(w);
                params.extend(b);
            }
            "Tanh" => act = Some(act.unwrap_or(Act::Tanh)),
            "Relu" => act = Some(act.unwrap_or(Act::Relu)),
            "Gather" | "Concat" | "Identity" => {}
            other => return Err(graph_err(&format!("unexpected operator {other}"))),
        }
    }
    if sizes.len() < 2 || sizes.last() != Some(&2) {
        return Err(graph_err("no Gemm chain ending in (v, ω)"));
    }
    let variant = match contract.variant {
        ContractVariant::Lpc => Variant::Lpc,
        ContractVariant::VqLpc => Variant::VqLpc,
        ContractVariant::Direct => return Err(graph_err("a direct policy has no decoder")),
    };
    let latent_dim = contract.latent_dim.unwrap_or(0);
    let codebook = match variant {
        Variant::VqLpc => init(tensors::CODEBOOK)
            .map(f32s)
            .ok_or_else(|| graph_err("a VQ-LPC decoder without its codebook"))?,
        Variant::Lpc => Vec::new(),
    };
    let support = Support::load(dir)
        .map_err(|e| DecoderImportError::Support {
            dir: dir.to_owned(),
            reason: e.to_string(),
        })?
        .ok_or_else(|| DecoderImportError::Support {
            dir: dir.to_owned(),
            reason: "missing".into(),
        })?;
    Ok(Controller {
        variant,
        conditioned: contract.conditioned,
        latent_dim,
        codebook,
        decoder: Net {
            sizes,
            act: act.unwrap_or(Act::Tanh),
            params,
            backend: Backend::Native,
        },
        action_scale: contract.action_scale.unwrap_or(support.action_scale),
        expert_actions: support.expert_actions,
        ood_threshold: support.threshold,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bundled_decoder_reads_back_to_the_same_file() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("models");
        for name in ["under_canopy", "under_canopy_vq"] {
            let dir = root.join(name);
            let c = from_model_dir(&dir).expect("reads back");
            let tmp = tempfile::tempdir().expect("tmp");
            let out = tmp.path().join("decoder.onnx");
            crate::export::write_decoder(&c, &out).expect("write");
            assert_eq!(
                std::fs::read(&out).expect("read"),
                std::fs::read(dir.join("decoder.onnx")).expect("read"),
                "{name}: the re-export differs from the bundled decoder"
            );
        }
    }
}
