//! Writing ONNX files: a small graph builder over `tract_onnx::pb` and the four Phantom model
//! shapes built with it (LPC / VQ-LPC encoder, decoder, single-file policy).
//!
//! The builder emits opset 17, IR version 8 (what onnxruntime and tract both read), f32 tensors
//! with a fixed batch dimension of 1, weights as `raw_data` initializers (little-endian), and the
//! contract as `metadata_props`. Tests and training export use it; the files it writes are the
//! ones the loader reads, so the tensor names come from [`crate::keys::tensors`].

use std::path::Path;

use prost::Message;
use tract_onnx::pb;

use crate::contract::{ModelContract, Variant};
use crate::keys::tensors;
use crate::mlp::{Activation, Dense, Mlp};

const OPSET: i64 = 17;
const IR_VERSION: i64 = 8;

/// Builds one ONNX graph node by node. Value names are generated (`t0`, `t1`, ...) unless the
/// caller renames a value into a graph output with [`GraphBuilder::output`].
#[derive(Debug, Default)]
pub struct GraphBuilder {
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<pb::TensorProto>,
    inputs: Vec<pb::ValueInfoProto>,
    outputs: Vec<pb::ValueInfoProto>,
    metadata: Vec<(String, String)>,
    next: usize,
}

fn value_info(
    name: &str,
    elem_type: pb::tensor_proto::DataType,
    dims: &[i64],
) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension::Value, Dimension};
    pb::ValueInfoProto {
        name: name.to_string(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: elem_type as i32,
                shape: Some(pb::TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|d| Dimension {
                            denotation: String::new(),
                            value: Some(Value::DimValue(*d)),
                        })
                        .collect(),
                }),
            })),
        }),
        ..Default::default()
    }
}

fn attr_int(name: &str, i: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}

fn attr_ints(name: &str, ints: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: ints.to_vec(),
        ..Default::default()
    }
}

fn attr_float(name: &str, f: f32) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Float as i32,
        f,
        ..Default::default()
    }
}

impl GraphBuilder {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    fn fresh(&mut self) -> String {
        self.next += 1;
        format!("t{}", self.next - 1)
    }

    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<pb::AttributeProto>) -> String {
        let out = self.fresh();
        self.nodes.push(pb::NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: format!("{op}_{out}"),
            op_type: op.to_string(),
            attribute: attrs,
            ..Default::default()
        });
        out
    }

    /// Declares an f32 graph input.
    pub fn input_f32(&mut self, name: &str, dims: &[i64]) -> String {
        self.inputs
            .push(value_info(name, pb::tensor_proto::DataType::Float, dims));
        name.to_string()
    }

    /// Declares an int64 graph input.
    pub fn input_i64(&mut self, name: &str, dims: &[i64]) -> String {
        self.inputs
            .push(value_info(name, pb::tensor_proto::DataType::Int64, dims));
        name.to_string()
    }

    /// Adds an f32 constant (weights), stored as little-endian `raw_data`.
    pub fn initializer_f32(&mut self, name: &str, dims: &[i64], data: &[f32]) -> String {
        self.initializers.push(pb::TensorProto {
            dims: dims.to_vec(),
            data_type: pb::tensor_proto::DataType::Float as i32,
            name: name.to_string(),
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name.to_string()
    }

    /// Adds an int64 constant (a shape), stored as little-endian `raw_data`.
    pub fn initializer_i64(&mut self, name: &str, dims: &[i64], data: &[i64]) -> String {
        self.initializers.push(pb::TensorProto {
            dims: dims.to_vec(),
            data_type: pb::tensor_proto::DataType::Int64 as i32,
            name: name.to_string(),
            raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name.to_string()
    }

    /// `Reshape(x, shape)`.
    pub fn reshape(&mut self, x: &str, shape: &[i64]) -> String {
        let id = self.next;
        let s = self.initializer_i64(&format!("shape{id}"), &[shape.len() as i64], shape);
        self.node("Reshape", &[x, &s], vec![])
    }

    /// `Flatten(x, axis)`: `[N, C, H, W]` → `[N, C·H·W]` for axis 1.
    pub fn flatten(&mut self, x: &str, axis: i64) -> String {
        self.node("Flatten", &[x], vec![attr_int("axis", axis)])
    }

    /// `Conv(x, W, b)` over `[N, C, H, W]`: weights `[out, in, k, k]` (PyTorch's
    /// `Conv2d` layout), square kernel, the same stride and zero padding on every side.
    #[allow(clippy::too_many_arguments)]
    pub fn conv2d(
        &mut self,
        x: &str,
        weight: &[f32],
        bias: &[f32],
        out_channels: usize,
        in_channels: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    ) -> String {
        let id = self.next;
        let (o, c, k) = (out_channels as i64, in_channels as i64, kernel as i64);
        let w = self.initializer_f32(&format!("cw{id}"), &[o, c, k, k], weight);
        let b = self.initializer_f32(&format!("cb{id}"), &[o], bias);
        let (s, p) = (stride as i64, pad as i64);
        self.node(
            "Conv",
            &[x, &w, &b],
            vec![
                attr_ints("kernel_shape", &[k, k]),
                attr_ints("strides", &[s, s]),
                attr_ints("pads", &[p, p, p, p]),
                attr_ints("dilations", &[1, 1]),
                attr_int("group", 1),
            ],
        )
    }

    /// `Gemm(x, W, b, transB=1)`: y = x Wᵀ + b with W in PyTorch's `[out, in]` layout.
    pub fn gemm(&mut self, x: &str, layer: &Dense) -> String {
        let id = self.next;
        let w = self.initializer_f32(
            &format!("w{id}"),
            &[layer.out_dim as i64, layer.in_dim as i64],
            &layer.weight,
        );
        let b = self.initializer_f32(&format!("b{id}"), &[layer.out_dim as i64], &layer.bias);
        self.node("Gemm", &[x, &w, &b], vec![attr_int("transB", 1)])
    }

    /// `Add(MatMul(x, Wᵀ), b)`: the same layer as [`Self::gemm`], written the way
    /// `torch.onnx.export` writes a Linear on inputs of rank ≠ 2.
    pub fn matmul_add(&mut self, x: &str, layer: &Dense) -> String {
        let id = self.next;
        let mut wt = vec![0.0; layer.weight.len()];
        for o in 0..layer.out_dim {
            for i in 0..layer.in_dim {
                wt[i * layer.out_dim + o] = layer.weight[o * layer.in_dim + i];
            }
        }
        let w = self.initializer_f32(
            &format!("wt{id}"),
            &[layer.in_dim as i64, layer.out_dim as i64],
            &wt,
        );
        let b = self.initializer_f32(&format!("b{id}"), &[layer.out_dim as i64], &layer.bias);
        let m = self.node("MatMul", &[x, &w], vec![]);
        self.node("Add", &[&m, &b], vec![])
    }

    /// Relu / Tanh / Elu.
    pub fn activation(&mut self, x: &str, a: Activation) -> String {
        match a {
            Activation::Relu => self.node("Relu", &[x], vec![]),
            Activation::Tanh => self.node("Tanh", &[x], vec![]),
            Activation::Elu { alpha } => self.node("Elu", &[x], vec![attr_float("alpha", alpha)]),
        }
    }

    /// The whole MLP: Gemm, activation, ..., Gemm.
    pub fn mlp(&mut self, x: &str, mlp: &Mlp) -> String {
        let mut cur = x.to_string();
        for (i, layer) in mlp.layers.iter().enumerate() {
            cur = self.gemm(&cur, layer);
            if i + 1 < mlp.layers.len() {
                cur = self.activation(&cur, mlp.activation);
            }
        }
        cur
    }

    /// `Concat` along `axis`.
    pub fn concat(&mut self, xs: &[&str], axis: i64) -> String {
        self.node("Concat", xs, vec![attr_int("axis", axis)])
    }

    /// `Add(a, b)` with ONNX broadcasting (`[K, 1] + [1, K]` is the `[K, K]` outer sum).
    pub fn add(&mut self, a: &str, b: &str) -> String {
        self.node("Add", &[a, b], vec![])
    }

    /// `Gather(data, indices, axis)`: the codebook lookup.
    pub fn gather(&mut self, data: &str, indices: &str, axis: i64) -> String {
        self.node("Gather", &[data, indices], vec![attr_int("axis", axis)])
    }

    /// `ArgMax` (first maximum on ties, as the runtime's own argmax), int64 output.
    pub fn argmax(&mut self, x: &str, axis: i64, keepdims: bool) -> String {
        self.node(
            "ArgMax",
            &[x],
            vec![
                attr_int("axis", axis),
                attr_int("keepdims", i64::from(keepdims)),
            ],
        )
    }

    /// Makes `value` a graph output called `name` (through `Identity`, so any value can be
    /// exposed under a contract name).
    pub fn output(
        &mut self,
        value: &str,
        name: &str,
        elem: pb::tensor_proto::DataType,
        dims: &[i64],
    ) {
        self.nodes.push(pb::NodeProto {
            input: vec![value.to_string()],
            output: vec![name.to_string()],
            name: format!("Identity_{name}"),
            op_type: "Identity".to_string(),
            ..Default::default()
        });
        self.outputs.push(value_info(name, elem, dims));
    }

    /// Shorthand for an f32 output.
    pub fn output_f32(&mut self, value: &str, name: &str, dims: &[i64]) {
        self.output(value, name, pb::tensor_proto::DataType::Float, dims)
    }

    /// Adds one `metadata_props` entry.
    pub fn metadata(&mut self, key: &str, value: &str) {
        self.metadata.push((key.to_string(), value.to_string()));
    }

    /// Adds the contract's entries.
    pub fn contract(&mut self, c: &ModelContract) {
        self.metadata.extend(c.to_metadata());
    }

    /// The finished ModelProto.
    pub fn build(self, graph_name: &str) -> pb::ModelProto {
        pb::ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "phantom_policy".to_string(),
            producer_version: env!("CARGO_PKG_VERSION").to_string(),
            graph: Some(pb::GraphProto {
                node: self.nodes,
                name: graph_name.to_string(),
                initializer: self.initializers,
                input: self.inputs,
                output: self.outputs,
                ..Default::default()
            }),
            metadata_props: self
                .metadata
                .into_iter()
                .map(|(key, value)| pb::StringStringEntryProto { key, value })
                .collect(),
            ..Default::default()
        }
    }
}

/// Serialises a model to protobuf bytes.
pub fn to_bytes(model: &pb::ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}

/// Writes a model to `path`.
pub fn write(model: &pb::ModelProto, path: &Path) -> std::io::Result<()> {
    std::fs::write(path, to_bytes(model))
}

/// Encoder: `obs [1, obs_dim]` → MLP → `latent_mean [1, M]` (LPC) or `logits [1, K]` (VQ-LPC).
/// The MLP's output width must be M or K accordingly.
pub fn encoder(mlp: &Mlp, contract: &ModelContract) -> pb::ModelProto {
    let mut g = GraphBuilder::new();
    let x = g.input_f32(tensors::OBS, &[1, mlp.in_dim() as i64]);
    let y = g.mlp(&x, mlp);
    let name = match contract.variant {
        Variant::VqLpc => tensors::LOGITS,
        _ => tensors::LATENT_MEAN,
    };
    g.output_f32(&y, name, &[1, mlp.out_dim() as i64]);
    g.contract(contract);
    g.build("phantom_encoder")
}

/// Decoder: LPC `latent [1, M]`, or VQ-LPC `code_index [1]` → `Gather(codebook [K, D])` →
/// `codeword [1, D]`; conditioned decoders `Concat` `last_action [1, 2]` after it; then MLP →
/// `action [1, 2]`. `codebook` is `[K, D]` row-major, required for VQ-LPC.
pub fn decoder(mlp: &Mlp, codebook: Option<&[f32]>, contract: &ModelContract) -> pb::ModelProto {
    let mut g = GraphBuilder::new();
    let d = contract.latent_dim.unwrap_or(0) as i64;
    let z = match (contract.variant, codebook) {
        (Variant::VqLpc, Some(cb)) => {
            let k = contract.codebook_size.unwrap_or(0) as i64;
            let cb = g.initializer_f32(tensors::CODEBOOK, &[k, d], cb);
            let idx = g.input_i64(tensors::CODE_INDEX, &[1]);
            let z = g.gather(&cb, &idx, 0);
            g.output_f32(&z, tensors::CODEWORD, &[1, d]);
            z
        }
        _ => g.input_f32(tensors::LATENT, &[1, d]),
    };
    let x = if contract.conditioned {
        let a = g.input_f32(tensors::LAST_ACTION, &[1, 2]);
        g.concat(&[&z, &a], 1)
    } else {
        z
    };
    let y = g.mlp(&x, mlp);
    g.output_f32(&y, tensors::ACTION, &[1, mlp.out_dim() as i64]);
    g.contract(contract);
    g.build("phantom_decoder")
}

/// Single-file policy (Isaac Lab export shape): `obs [1, obs_dim]` → MLP → `actions [1, 2]`.
pub fn direct_policy(mlp: &Mlp, contract: &ModelContract) -> pb::ModelProto {
    let mut g = GraphBuilder::new();
    let x = g.input_f32(tensors::OBS, &[1, mlp.in_dim() as i64]);
    let y = g.mlp(&x, mlp);
    g.output_f32(&y, tensors::ACTIONS, &[1, mlp.out_dim() as i64]);
    g.contract(contract);
    g.build("phantom_policy")
}
