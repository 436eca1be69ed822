//! The row-perception backbone: a small CNN on the robot's `[bands, cells_y, cells_x]` grid
//! regressing the corridor's geometry (heading rad, offset m, spacing m).
//!
//! Network: [`ConvNet`] trunk (conv 3×3 + ReLU layers), flattened, then an MLP head
//! ([`Net`], ReLU, linear output). Trained on normalised targets
//! `t = (y − TARGET_MEAN) / TARGET_SCALE`; the export bakes the inverse into the head's last
//! layer, so `row_geometry.onnx` outputs physical units. Loss: mean squared error of the
//! normalised targets. Optimiser: Adam over the trunk's and the head's flat parameters.
//!
//! **ONNX** ([`RowCnn::to_onnx`]): `obs [1, B·H·W]` (the observation the encoder contract
//! describes) → `Reshape [1, B, H, W]` → (`Conv`, `Relu`)… → `Flatten` → (`Gemm`, `Relu`)… →
//! `Gemm` → the named output. A Stage II encoder is the same graph with another head
//! ([`RowCnn::with_head`]): the trunk initialises it, fine-tuned or frozen.
use phantom_policy::export::{self, GraphBuilder};
use phantom_policy::{Activation, Mlp};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::conv::{ConvNet, ConvShapeError, ConvSpec, ConvTape};
use crate::nn::{Act, Net, Tape};

/// Mean of each target (heading rad, offset m, spacing m) in the normalisation.
pub const TARGET_MEAN: [f32; 3] = [0.0, 0.0, 0.72];
/// Scale of each target.
pub const TARGET_SCALE: [f32; 3] = [0.3, 0.15, 0.1];

/// The CNN: trunk and head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowCnn {
    /// Convolutions.
    pub trunk: ConvNet,
    /// The MLP on the flattened trunk output (normalised targets out).
    pub head: Net,
}

/// What a forward pass keeps for backward.
#[derive(Debug, Default)]
pub struct RowCnnTape {
    trunk: ConvTape,
    head: Tape,
}

impl RowCnn {
    /// The default backbone for a `[bands, cells_y, cells_x]` grid: conv 3→16 (stride 1),
    /// 16→32 (stride 2), 32→32 (stride 2), then 64 hidden, 3 outputs.
    pub fn new(input: [usize; 3], rng: &mut Pcg64) -> Result<Self, ConvShapeError> {
        let conv = |out_channels, stride| ConvSpec {
            out_channels,
            kernel: 3,
            stride,
            pad: 1,
        };
        let trunk = ConvNet::new(input, &[conv(16, 1), conv(32, 2), conv(32, 2)], rng)?;
        let head = Net::new(&[trunk.out_len(), 64, 3], Act::Relu, 1.0, rng);
        Ok(Self { trunk, head })
    }

    /// The same trunk with `head` on it (a Stage II encoder's).
    pub fn with_head(&self, head: Net) -> Self {
        Self {
            trunk: self.trunk.clone(),
            head,
        }
    }

    /// Forward of `batch` observations → `[batch, out]` (normalised targets).
    pub fn forward(&self, x: &[f32], batch: usize, tape: &mut RowCnnTape) -> Vec<f32> {
        let f = self.trunk.forward(x, batch, &mut tape.trunk);
        self.head.forward(&f, batch, &mut tape.head)
    }

    /// Forward without a tape.
    pub fn predict(&self, x: &[f32], batch: usize) -> Vec<f32> {
        self.forward(x, batch, &mut RowCnnTape::default())
    }

    /// Backward from dL/dy: accumulates into the trunk's and the head's gradients.
    pub fn backward(
        &self,
        tape: &RowCnnTape,
        dy: &[f32],
        grad_trunk: &mut [f32],
        grad_head: &mut [f32],
    ) {
        let df = self.head.backward(&tape.head, dy, grad_head);
        self.trunk.backward(&tape.trunk, &df, grad_trunk);
    }

    /// Heading (rad), offset (m), spacing (m) of one observation's prediction.
    pub fn geometry(out: &[f32]) -> [f64; 3] {
        std::array::from_fn(|k| f64::from(out[k] * TARGET_SCALE[k] + TARGET_MEAN[k]))
    }

    /// The head in physical units: the last layer scaled by `TARGET_SCALE`, shifted by
    /// `TARGET_MEAN`.
    pub fn physical_head(&self) -> Mlp {
        let mut mlp = self.head.to_mlp();
        if let Some(last) = mlp.layers.last_mut() {
            for o in 0..last.out_dim.min(3) {
                for w in &mut last.weight[o * last.in_dim..(o + 1) * last.in_dim] {
                    *w *= TARGET_SCALE[o];
                }
                last.bias[o] = last.bias[o] * TARGET_SCALE[o] + TARGET_MEAN[o];
            }
        }
        mlp
    }

    /// The ONNX file: `obs` in, `output` (`[1, head out]`) out, `head` on the trunk (module
    /// docs); `metadata` as `metadata_props`.
    pub fn onnx(&self, head: &Mlp, output: &str, metadata: &[(String, String)]) -> Vec<u8> {
        let [c, h, w] = self.trunk.input;
        let mut g = GraphBuilder::new();
        let x = g.input_f32(phantom_policy::keys::tensors::OBS, &[1, (c * h * w) as i64]);
        let grid = g.reshape(&x, &[1, c as i64, h as i64, w as i64]);
        let cur = self.trunk_onnx(&mut g, &grid);
        let y = g.mlp(&cur, head);
        g.output_f32(&y, output, &[1, head.out_dim() as i64]);
        for (k, v) in metadata {
            g.metadata(k, v);
        }
        export::to_bytes(&g.build("phantom_row_cnn"))
    }

    /// The trunk into `g`: `grid` (`[1, B, H, W]`) → (`Conv`, `Relu`)… → `Flatten` `[1, F]`.
    pub fn trunk_onnx(&self, g: &mut GraphBuilder, grid: &str) -> String {
        let mut cur = grid.to_string();
        let mut in_c = self.trunk.input[0];
        for (l, spec) in self.trunk.layers.iter().enumerate() {
            let (wt, b) = self.trunk.layer_params(l).unwrap_or((&[], &[]));
            cur = g.conv2d(
                &cur,
                wt,
                b,
                spec.out_channels,
                in_c,
                spec.kernel,
                spec.stride,
                spec.pad,
            );
            cur = g.activation(&cur, Activation::Relu);
            in_c = spec.out_channels;
        }
        g.flatten(&cur, 1)
    }

    /// `row_geometry.onnx`: the backbone with its physical head, output `row_geometry`
    /// (heading rad, offset m, spacing m).
    pub fn to_onnx(&self, metadata: &[(String, String)]) -> Vec<u8> {
        self.onnx(&self.physical_head(), "row_geometry", metadata)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn the_whole_network_backpropagates() {
        let mut rng = Pcg64::seed_from_u64(3);
        let net = RowCnn::new([2, 8, 8], &mut rng).expect("fits");
        let x: Vec<f32> = (0..2 * 128).map(|_| rng.random_range(0.0..1.0)).collect();
        let r: Vec<f32> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
        let loss = |n: &RowCnn| -> f64 {
            n.predict(&x, 2)
                .iter()
                .zip(&r)
                .map(|(y, r)| f64::from(*y) * f64::from(*r))
                .sum()
        };
        let mut tape = RowCnnTape::default();
        net.forward(&x, 2, &mut tape);
        let (mut gt, mut gh) = (
            vec![0.0; net.trunk.params.len()],
            vec![0.0; net.head.params.len()],
        );
        net.backward(&tape, &r, &mut gt, &mut gh);
        // Central differences in f32 at two steps; where they disagree a ReLU kink lies in
        // between and the parameter is skipped (at most a few).
        let fd = |k: usize, h: f32| {
            let (mut p, mut m) = (net.clone(), net.clone());
            p.trunk.params[k] += h;
            m.trunk.params[k] -= h;
            (loss(&p) - loss(&m)) / (2.0 * f64::from(h))
        };
        let (mut checked, mut kinks) = (0, 0);
        for k in (0..net.trunk.params.len()).step_by(37) {
            let (a, b) = (fd(k, 2e-3), fd(k, 1e-3));
            if (a - b).abs() > 2e-3 {
                kinks += 1;
                continue;
            }
            assert!(
                (b - f64::from(gt[k])).abs() < 3e-3,
                "trunk {k}: {b} vs {}",
                gt[k]
            );
            checked += usize::from(gt[k] != 0.0);
        }
        assert!(
            checked >= 20 && kinks <= 5,
            "{checked} checked, {kinks} kinks"
        );
        // The physical head is the normalised one rescaled.
        let y = net.predict(&x[..128], 1);
        let phys = net.physical_head();
        let f = net.trunk.predict(&x[..128], 1);
        let z = phys.forward(&f);
        let want = RowCnn::geometry(&y);
        for k in 0..3 {
            assert!(
                (f64::from(z[k]) - want[k]).abs() < 1e-5,
                "{z:?} vs {want:?}"
            );
        }
    }
}
