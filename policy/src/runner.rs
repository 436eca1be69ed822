//! One ONNX model on tract: decode, contract, I/O check, optimise, and a reusable run state.
//!
//! Hot-path allocation: the input tensors are allocated once and written in place each step
//! (tract drops its references to them at the end of a run, so they are uniquely owned again),
//! and the run state is reused. tract itself still allocates the intermediate and output
//! tensors of each run; that is its execution model and cannot be turned off from outside.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use prost::Message;
use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::contract::ModelContract;
use crate::error::PolicyError;

/// Element type of a contract tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Elem {
    F32,
    I64,
}

impl Elem {
    fn onnx(self) -> i32 {
        match self {
            Elem::F32 => pb::tensor_proto::DataType::Float as i32,
            Elem::I64 => pb::tensor_proto::DataType::Int64 as i32,
        }
    }
}

/// A tensor the contract requires: name, element type, shape (batch 1 included).
#[derive(Debug, Clone)]
pub(crate) struct TensorSpec {
    pub name: &'static str,
    pub elem: Elem,
    pub shape: Vec<usize>,
}

/// A decoded file: its proto (graph still to be built; taken by [`Runner::build`]) and its
/// contract.
#[derive(Debug)]
pub(crate) struct ModelFile {
    pub path: PathBuf,
    pub proto: pb::ModelProto,
    pub contract: ModelContract,
}

impl ModelFile {
    /// Reads and decodes `path`, and parses its contract.
    pub fn read(path: &Path) -> Result<Self, PolicyError> {
        let bytes = std::fs::read(path).map_err(|source| PolicyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Decodes `bytes`; `path` is only used to name the model in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, PolicyError> {
        let path = path.to_path_buf();
        let proto = pb::ModelProto::decode(bytes).map_err(|source| PolicyError::Decode {
            path: path.clone(),
            source,
        })?;
        // prost accepts an empty or foreign message as a default ModelProto; a graph-less one is
        // not a model, whatever its bytes were.
        if proto.graph.is_none() {
            return Err(PolicyError::Tensor {
                path,
                tensor: "<graph>".to_string(),
                problem: "the file has no graph (not an ONNX model, or truncated)".to_string(),
            });
        }
        let contract = ModelContract::from_metadata(
            proto
                .metadata_props
                .iter()
                .map(|e| (e.key.as_str(), e.value.as_str())),
        )
        .map_err(|source| PolicyError::Contract {
            path: path.clone(),
            source,
        })?;
        Ok(ModelFile {
            path,
            proto,
            contract,
        })
    }
}

fn describe_dims(shape: &Option<pb::TensorShapeProto>) -> String {
    use pb::tensor_shape_proto::dimension::Value;
    match shape {
        None => "unknown".to_string(),
        Some(s) => {
            let d: Vec<String> = s
                .dim
                .iter()
                .map(|d| match &d.value {
                    Some(Value::DimValue(v)) => v.to_string(),
                    Some(Value::DimParam(p)) => p.clone(),
                    None => "?".to_string(),
                })
                .collect();
            format!("[{}]", d.join(", "))
        }
    }
}

/// Checks one declared graph value against a spec. A symbolic (or absent) dimension is accepted
/// only at axis 0, the batch axis, which is then fixed to 1.
fn check_value(
    path: &Path,
    info: &pb::ValueInfoProto,
    spec: &TensorSpec,
) -> Result<(), PolicyError> {
    use pb::tensor_shape_proto::dimension::Value;
    let err = |problem: String| PolicyError::Tensor {
        path: path.to_path_buf(),
        tensor: spec.name.to_string(),
        problem,
    };
    let Some(pb::type_proto::Value::TensorType(t)) =
        info.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return Err(err("not declared as a tensor".to_string()));
    };
    if t.elem_type != spec.elem.onnx() {
        return Err(err(format!(
            "element type {} in the file, expected {:?}",
            t.elem_type, spec.elem
        )));
    }
    let expected = format!("{:?}", spec.shape);
    let Some(shape) = &t.shape else {
        return Ok(()); // undeclared shape: tract gets the contract's, and checks the graph with it
    };
    let ok = shape.dim.len() == spec.shape.len()
        && shape
            .dim
            .iter()
            .zip(&spec.shape)
            .enumerate()
            .all(|(axis, (d, want))| match &d.value {
                Some(Value::DimValue(v)) => *v == *want as i64,
                Some(Value::DimParam(_)) | None => axis == 0,
            });
    if !ok {
        return Err(err(format!(
            "shape {} in the file, expected {expected}",
            describe_dims(&t.shape)
        )));
    }
    Ok(())
}

/// A model ready to run: optimised plan, reusable state and input tensors.
pub(crate) struct Runner {
    path: PathBuf,
    state: TypedSimpleState,
    /// Input tensors in the graph's input order, reused across steps.
    inputs: Vec<Option<Arc<Tensor>>>,
    input_specs: Vec<TensorSpec>,
}

impl std::fmt::Debug for Runner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runner")
            .field("path", &self.path)
            .field("inputs", &self.input_specs)
            .finish()
    }
}

fn tract_err(path: &Path, e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Tract {
        path: path.to_path_buf(),
        message: format!("{e:#}"),
    }
}

impl Runner {
    /// Checks the graph's I/O against `inputs` / `outputs` (by name; inputs may be declared in
    /// any order) and builds the tract plan with only `outputs` kept (others are pruned).
    ///
    /// Takes the file's proto and frees it as soon as tract has its own copy of the weights,
    /// before optimisation packs them again: at load, the proto, tract's tensors and the packed
    /// weights would otherwise all be alive at once (3 × 12.6 MB for a 12288-256 first layer,
    /// most of the node's peak memory).
    pub fn build(
        file: &mut ModelFile,
        inputs: &[TensorSpec],
        outputs: &[TensorSpec],
    ) -> Result<Self, PolicyError> {
        let proto = std::mem::take(&mut file.proto);
        let path = &file.path;
        let graph = proto
            .graph
            .as_ref()
            .ok_or_else(|| tract_err(path, "no graph"))?;
        let init: std::collections::HashSet<&str> =
            graph.initializer.iter().map(|t| t.name.as_str()).collect();
        let graph_inputs: Vec<&pb::ValueInfoProto> = graph
            .input
            .iter()
            .filter(|i| !init.contains(i.name.as_str()))
            .collect();
        // Every declared input must be one the contract feeds, and every contract input present.
        for gi in &graph_inputs {
            if !inputs.iter().any(|s| s.name == gi.name) {
                return Err(PolicyError::Tensor {
                    path: path.clone(),
                    tensor: gi.name.clone(),
                    problem: format!(
                        "unexpected graph input; this model kind takes {:?}",
                        inputs.iter().map(|s| s.name).collect::<Vec<_>>()
                    ),
                });
            }
        }
        let mut ordered = Vec::with_capacity(inputs.len());
        for gi in &graph_inputs {
            for spec in inputs {
                if spec.name == gi.name {
                    check_value(path, gi, spec)?;
                    ordered.push(spec.clone());
                }
            }
        }
        for spec in inputs {
            if !graph_inputs.iter().any(|gi| gi.name == spec.name) {
                return Err(PolicyError::Tensor {
                    path: path.clone(),
                    tensor: spec.name.to_string(),
                    problem: "missing graph input".to_string(),
                });
            }
        }
        for spec in outputs {
            match graph.output.iter().find(|o| o.name == spec.name) {
                Some(o) => check_value(path, o, spec)?,
                None => {
                    return Err(PolicyError::Tensor {
                        path: path.clone(),
                        tensor: spec.name.to_string(),
                        problem: format!(
                            "missing graph output (the file has {:?})",
                            graph
                                .output
                                .iter()
                                .map(|o| o.name.as_str())
                                .collect::<Vec<_>>()
                        ),
                    })
                }
            }
        }

        let mut model = tract_onnx::onnx()
            .model_for_proto_model(&proto)
            .map_err(|e| tract_err(path, e))?;
        drop(proto);
        for (ix, spec) in ordered.iter().enumerate() {
            let fact = match spec.elem {
                Elem::F32 => f32::fact(spec.shape.clone()),
                Elem::I64 => i64::fact(spec.shape.clone()),
            };
            model
                .set_input_fact(ix, fact.into())
                .map_err(|e| tract_err(path, e))?;
        }
        model
            .select_outputs_by_name(outputs.iter().map(|s| s.name))
            .map_err(|e| tract_err(path, e))?;
        let typed = model.into_optimized().map_err(|e| tract_err(path, e))?;
        // The optimised graph must produce what the contract says; a graph whose declared output
        // shape lies would otherwise fail only at the first step.
        for (ix, spec) in outputs.iter().enumerate() {
            let fact = typed.output_fact(ix).map_err(|e| tract_err(path, e))?;
            let shape = fact.shape.as_concrete().map(|s| s.to_vec());
            if shape.as_deref() != Some(spec.shape.as_slice()) {
                return Err(PolicyError::Tensor {
                    path: path.clone(),
                    tensor: spec.name.to_string(),
                    problem: format!(
                        "the graph computes shape {:?}, expected {:?}",
                        fact.shape, spec.shape
                    ),
                });
            }
        }
        let plan = typed.into_runnable().map_err(|e| tract_err(path, e))?;
        let state = plan.spawn().map_err(|e| tract_err(path, e))?;
        let mut tensors = Vec::with_capacity(ordered.len());
        for spec in &ordered {
            let t = match spec.elem {
                Elem::F32 => Tensor::zero::<f32>(&spec.shape),
                Elem::I64 => Tensor::zero::<i64>(&spec.shape),
            }
            .map_err(|e| tract_err(path, e))?;
            tensors.push(Some(Arc::new(t)));
        }
        Ok(Runner {
            path: path.clone(),
            state,
            inputs: tensors,
            input_specs: ordered,
        })
    }

    fn slot(&self, name: &str) -> Result<usize, PolicyError> {
        self.input_specs
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| tract_err(&self.path, format!("no input {name}")))
    }

    /// Mutable access to input `ix`; reallocates only if tract still holds it (it does not after
    /// a completed run, so the steady state allocates nothing here).
    fn input_mut<'a>(
        path: &Path,
        slot: &'a mut Option<Arc<Tensor>>,
        spec: &TensorSpec,
    ) -> Result<&'a mut Tensor, PolicyError> {
        let unique = slot.as_mut().is_some_and(|a| Arc::get_mut(a).is_some());
        if !unique {
            let t = match spec.elem {
                Elem::F32 => Tensor::zero::<f32>(&spec.shape),
                Elem::I64 => Tensor::zero::<i64>(&spec.shape),
            }
            .map_err(|e| tract_err(path, e))?;
            *slot = Some(Arc::new(t));
        }
        slot.as_mut()
            .and_then(Arc::get_mut)
            .ok_or_else(|| tract_err(path, "input tensor is shared"))
    }

    /// Writes an f32 input; `data` must have the spec's length.
    pub fn set_f32(&mut self, name: &str, data: &[f32]) -> Result<(), PolicyError> {
        let ix = self.slot(name)?;
        let path = &self.path;
        let t = Self::input_mut(path, &mut self.inputs[ix], &self.input_specs[ix])?;
        let mut view = t.try_as_plain_ram_mut().map_err(|e| tract_err(path, e))?;
        let s = view.as_slice_mut::<f32>().map_err(|e| tract_err(path, e))?;
        if s.len() != data.len() {
            return Err(tract_err(
                path,
                format!("input {name}: {} values for {}", data.len(), s.len()),
            ));
        }
        s.copy_from_slice(data);
        Ok(())
    }

    /// Writes a one-element int64 input.
    pub fn set_i64(&mut self, name: &str, value: i64) -> Result<(), PolicyError> {
        let ix = self.slot(name)?;
        let path = &self.path;
        let t = Self::input_mut(path, &mut self.inputs[ix], &self.input_specs[ix])?;
        let mut view = t.try_as_plain_ram_mut().map_err(|e| tract_err(path, e))?;
        let s = view.as_slice_mut::<i64>().map_err(|e| tract_err(path, e))?;
        match s.first_mut() {
            Some(v) => *v = value,
            None => return Err(tract_err(path, format!("input {name} is empty"))),
        }
        Ok(())
    }

    /// Runs the plan; the outputs are in the order of `outputs` given to [`Runner::build`].
    pub fn run(&mut self) -> Result<TVec<TValue>, PolicyError> {
        let mut inputs: TVec<TValue> = tvec![];
        for t in &self.inputs {
            match t {
                Some(t) => inputs.push(TValue::from_const(Arc::clone(t))),
                None => return Err(tract_err(&self.path, "input not set")),
            }
        }
        self.state.run(inputs).map_err(|e| tract_err(&self.path, e))
    }

    /// Copies output `ix` (f32) into `dst`, which must have the output's length.
    pub fn read_f32(
        &self,
        outputs: &TVec<TValue>,
        ix: usize,
        dst: &mut [f32],
    ) -> Result<(), PolicyError> {
        let t = outputs
            .get(ix)
            .ok_or_else(|| tract_err(&self.path, format!("no output {ix}")))?;
        let view = t.try_as_plain_ram().map_err(|e| tract_err(&self.path, e))?;
        let s = view
            .as_slice::<f32>()
            .map_err(|e| tract_err(&self.path, e))?;
        if s.len() != dst.len() {
            return Err(tract_err(
                &self.path,
                format!("output {ix}: {} values, expected {}", s.len(), dst.len()),
            ));
        }
        dst.copy_from_slice(s);
        Ok(())
    }
}
