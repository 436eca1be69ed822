//! A stack of 2D convolutions with ReLU, forward and backward, in deterministic f32: the
//! trunk of the row-perception CNN and of a Stage II encoder on the grid.
//!
//! Layer `l` maps `[C_l, H_l, W_l]` to `[O_l, H_{l+1}, W_{l+1}]`,
//! `y[o, i, j] = relu(b[o] + Σ_{c, u, v} W[o, c, u, v] · x[c, s·i + u − p, s·j + v − p])`
//! (zero padding `p`, stride `s`, square kernel `k`; `H_{l+1} = (H_l + 2p − k)/s + 1`), the
//! ONNX `Conv` (and `torch.nn.Conv2d`) with weights `[O, C, k, k]`. Computed by im2col: per
//! sample and output pixel the receptive field is copied into one row of length `C·k·k`, so
//! each output is one dot product of a weight row with a column row, summed in a fixed order
//! (eight accumulators, as `nn.rs`); backward accumulates dW and dcols with the same rows
//! (axpy) and scatters dcols back (col2im) in a fixed order. A seed gives the same bits.
//!
//! Parameters live in one flat `Vec<f32>` (layer by layer: weight then bias), so `nn::Adam` and
//! `nn::clip_grad_norm` run over them as over an MLP's.
use rand::RngExt;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::nn::{axpy, dot};

/// One convolution layer's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvSpec {
    /// Output channels.
    pub out_channels: usize,
    /// Kernel side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on every side.
    pub pad: usize,
}

/// A convolution stack, each layer followed by ReLU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvNet {
    /// Input `[channels, height, width]`.
    pub input: [usize; 3],
    /// The layers.
    pub layers: Vec<ConvSpec>,
    /// Weights `[O, C, k, k]` then bias `[O]`, layer by layer.
    pub params: Vec<f32>,
}

/// What the forward pass keeps for backward: per layer its columns and its output.
#[derive(Debug, Clone, Default)]
pub struct ConvTape {
    cols: Vec<Vec<f32>>,
    outs: Vec<Vec<f32>>,
    batch: usize,
}

/// A layer's geometry, derived.
#[derive(Debug, Clone, Copy)]
struct Geo {
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    s: usize,
    p: usize,
    oh: usize,
    ow: usize,
    /// Offset of its weights in `params`.
    off: usize,
}

impl Geo {
    fn row(&self) -> usize {
        self.c * self.k * self.k
    }
    fn pixels(&self) -> usize {
        self.oh * self.ow
    }
}

/// Why a layer list does not fit its input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("conv layer {layer}: {reason}")]
pub struct ConvShapeError {
    /// The layer.
    pub layer: usize,
    /// What does not fit.
    pub reason: String,
}

impl ConvNet {
    /// PyTorch-default initialisation (uniform ±1/√fan_in, fan_in = C·k·k) from `rng`.
    pub fn new(
        input: [usize; 3],
        layers: &[ConvSpec],
        rng: &mut Pcg64,
    ) -> Result<Self, ConvShapeError> {
        let mut net = Self {
            input,
            layers: layers.to_vec(),
            params: Vec::new(),
        };
        let geos = net.geometry()?;
        for g in &geos {
            let bound = 1.0 / (g.row() as f32).sqrt();
            net.params
                .extend((0..g.o * g.row()).map(|_| rng.random_range(-bound..bound)));
            net.params
                .extend((0..g.o).map(|_| rng.random_range(-bound..bound)));
        }
        Ok(net)
    }

    fn geometry(&self) -> Result<Vec<Geo>, ConvShapeError> {
        let [mut c, mut h, mut w] = self.input;
        let mut off = 0;
        let mut out = Vec::new();
        for (l, s) in self.layers.iter().enumerate() {
            let bad = |reason: String| ConvShapeError { layer: l, reason };
            if s.kernel == 0 || s.stride == 0 || s.out_channels == 0 || c == 0 {
                return Err(bad("kernel, stride and channels must be ≥ 1".into()));
            }
            if h + 2 * s.pad < s.kernel || w + 2 * s.pad < s.kernel {
                return Err(bad(format!(
                    "kernel {} larger than the padded {h}×{w} input",
                    s.kernel
                )));
            }
            let (oh, ow) = (
                (h + 2 * s.pad - s.kernel) / s.stride + 1,
                (w + 2 * s.pad - s.kernel) / s.stride + 1,
            );
            out.push(Geo {
                c,
                h,
                w,
                o: s.out_channels,
                k: s.kernel,
                s: s.stride,
                p: s.pad,
                oh,
                ow,
                off,
            });
            off += s.out_channels * c * s.kernel * s.kernel + s.out_channels;
            (c, h, w) = (s.out_channels, oh, ow);
        }
        Ok(out)
    }

    fn geos(&self) -> Vec<Geo> {
        // `new` checked the layers against the input; a deserialized net is checked by
        // `validate`.
        self.geometry().unwrap_or_default()
    }

    /// Checks the layers against the input and the parameter count against the layers.
    pub fn validate(&self) -> Result<(), ConvShapeError> {
        let geos = self.geometry()?;
        let want: usize = geos.iter().map(|g| g.o * g.row() + g.o).sum();
        if want != self.params.len() {
            return Err(ConvShapeError {
                layer: self.layers.len(),
                reason: format!("{} parameters, the layers need {want}", self.params.len()),
            });
        }
        Ok(())
    }

    /// Floats per input sample.
    pub fn in_len(&self) -> usize {
        self.input.iter().product()
    }

    /// Output `[channels, height, width]` per sample.
    pub fn output_shape(&self) -> [usize; 3] {
        self.geos().last().map_or(self.input, |g| [g.o, g.oh, g.ow])
    }

    /// Floats per output sample (the flattened width a head takes).
    pub fn out_len(&self) -> usize {
        self.output_shape().iter().product()
    }

    /// A layer's weights `[O, C, k, k]` and bias `[O]`.
    pub fn layer_params(&self, l: usize) -> Option<(&[f32], &[f32])> {
        let g = *self.geos().get(l)?;
        let (w, rest) = self.params[g.off..].split_at(g.o * g.row());
        Some((w, &rest[..g.o]))
    }

    fn im2col(g: &Geo, x: &[f32], cols: &mut [f32]) {
        let row = g.row();
        for i in 0..g.oh {
            for j in 0..g.ow {
                let dst = &mut cols[(i * g.ow + j) * row..(i * g.ow + j + 1) * row];
                let mut n = 0;
                for c in 0..g.c {
                    for u in 0..g.k {
                        let y = (g.s * i + u) as isize - g.p as isize;
                        for v in 0..g.k {
                            let xx = (g.s * j + v) as isize - g.p as isize;
                            dst[n] =
                                if y >= 0 && xx >= 0 && (y as usize) < g.h && (xx as usize) < g.w {
                                    x[(c * g.h + y as usize) * g.w + xx as usize]
                                } else {
                                    0.0
                                };
                            n += 1;
                        }
                    }
                }
            }
        }
    }

    fn col2im(g: &Geo, dcols: &[f32], dx: &mut [f32]) {
        let row = g.row();
        for i in 0..g.oh {
            for j in 0..g.ow {
                let src = &dcols[(i * g.ow + j) * row..(i * g.ow + j + 1) * row];
                let mut n = 0;
                for c in 0..g.c {
                    for u in 0..g.k {
                        let y = (g.s * i + u) as isize - g.p as isize;
                        for v in 0..g.k {
                            let xx = (g.s * j + v) as isize - g.p as isize;
                            if y >= 0 && xx >= 0 && (y as usize) < g.h && (xx as usize) < g.w {
                                dx[(c * g.h + y as usize) * g.w + xx as usize] += src[n];
                            }
                            n += 1;
                        }
                    }
                }
            }
        }
    }

    /// Forward pass of `batch` samples (`[batch, C, H, W]`) → `[batch, O, H', W']` (after the
    /// last ReLU), recording what backward needs in `tape`.
    pub fn forward(&self, x: &[f32], batch: usize, tape: &mut ConvTape) -> Vec<f32> {
        tape.cols.clear();
        tape.outs.clear();
        tape.batch = batch;
        let mut cur = x.to_vec();
        for g in self.geos() {
            let (row, pix) = (g.row(), g.pixels());
            let w = &self.params[g.off..g.off + g.o * row];
            let b = &self.params[g.off + g.o * row..g.off + g.o * row + g.o];
            let mut cols = vec![0.0f32; batch * pix * row];
            let mut y = vec![0.0f32; batch * g.o * pix];
            for n in 0..batch {
                let xs = &cur[n * g.c * g.h * g.w..(n + 1) * g.c * g.h * g.w];
                let cs = &mut cols[n * pix * row..(n + 1) * pix * row];
                Self::im2col(&g, xs, cs);
                let ys = &mut y[n * g.o * pix..(n + 1) * g.o * pix];
                for o in 0..g.o {
                    let wo = &w[o * row..(o + 1) * row];
                    for q in 0..pix {
                        ys[o * pix + q] = (dot(wo, &cs[q * row..(q + 1) * row]) + b[o]).max(0.0);
                    }
                }
            }
            tape.cols.push(cols);
            cur = y.clone();
            tape.outs.push(y);
        }
        cur
    }

    /// Forward without a tape.
    pub fn predict(&self, x: &[f32], batch: usize) -> Vec<f32> {
        self.forward(x, batch, &mut ConvTape::default())
    }

    /// Backward pass: given dL/dy (`[batch, O, H', W']`), accumulates dL/dθ into `grad` (the
    /// layout of `params`) and returns dL/dx.
    pub fn backward(&self, tape: &ConvTape, dy: &[f32], grad: &mut [f32]) -> Vec<f32> {
        let batch = tape.batch;
        let geos = self.geos();
        let mut d = dy.to_vec();
        for (l, g) in geos.iter().enumerate().rev() {
            let (row, pix) = (g.row(), g.pixels());
            // Through the ReLU.
            for (dv, y) in d.iter_mut().zip(&tape.outs[l]) {
                if *y <= 0.0 {
                    *dv = 0.0;
                }
            }
            let w = &self.params[g.off..g.off + g.o * row];
            let (gw, gb) = grad[g.off..g.off + g.o * row + g.o].split_at_mut(g.o * row);
            let cols = &tape.cols[l];
            let mut dx = vec![0.0f32; batch * g.c * g.h * g.w];
            let mut dcols = vec![0.0f32; pix * row];
            for n in 0..batch {
                let cs = &cols[n * pix * row..(n + 1) * pix * row];
                let ds = &d[n * g.o * pix..(n + 1) * g.o * pix];
                dcols.iter_mut().for_each(|v| *v = 0.0);
                for o in 0..g.o {
                    let wo = &w[o * row..(o + 1) * row];
                    for q in 0..pix {
                        let gq = ds[o * pix + q];
                        if gq != 0.0 {
                            axpy(
                                gq,
                                &cs[q * row..(q + 1) * row],
                                &mut gw[o * row..(o + 1) * row],
                            );
                            axpy(gq, wo, &mut dcols[q * row..(q + 1) * row]);
                            gb[o] += gq;
                        }
                    }
                }
                Self::col2im(
                    g,
                    &dcols,
                    &mut dx[n * g.c * g.h * g.w..(n + 1) * g.c * g.h * g.w],
                );
            }
            d = dx;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The convolution computed directly from its definition, in f64, with parameters
    /// `params` (the layout of `net.params`).
    fn reference(net: &ConvNet, params: &[f64], x: &[f64]) -> Vec<f64> {
        let mut cur = x.to_vec();
        for g in net.geos() {
            let w = &params[g.off..g.off + g.o * g.row()];
            let b = &params[g.off + g.o * g.row()..g.off + g.o * g.row() + g.o];
            let mut y = vec![0.0f64; g.o * g.oh * g.ow];
            for o in 0..g.o {
                for i in 0..g.oh {
                    for j in 0..g.ow {
                        let mut s = b[o];
                        for c in 0..g.c {
                            for u in 0..g.k {
                                for v in 0..g.k {
                                    let (yy, xx) = (
                                        (g.s * i + u) as isize - g.p as isize,
                                        (g.s * j + v) as isize - g.p as isize,
                                    );
                                    if yy < 0 || xx < 0 || yy as usize >= g.h || xx as usize >= g.w
                                    {
                                        continue;
                                    }
                                    s += w[((o * g.c + c) * g.k + u) * g.k + v]
                                        * cur[(c * g.h + yy as usize) * g.w + xx as usize];
                                }
                            }
                        }
                        y[(o * g.oh + i) * g.ow + j] = s.max(0.0);
                    }
                }
            }
            cur = y;
        }
        cur
    }

    fn f64s(v: &[f32]) -> Vec<f64> {
        v.iter().map(|x| f64::from(*x)).collect()
    }

    fn net(rng: &mut Pcg64) -> ConvNet {
        ConvNet::new(
            [2, 7, 6],
            &[
                ConvSpec {
                    out_channels: 3,
                    kernel: 3,
                    stride: 1,
                    pad: 1,
                },
                ConvSpec {
                    out_channels: 4,
                    kernel: 3,
                    stride: 2,
                    pad: 1,
                },
                ConvSpec {
                    out_channels: 2,
                    kernel: 2,
                    stride: 1,
                    pad: 0,
                },
            ],
            rng,
        )
        .expect("fits")
    }

    #[test]
    fn forward_matches_the_definition() {
        let mut rng = Pcg64::seed_from_u64(1);
        let net = net(&mut rng);
        // 7×6 → 7×6 → 4×3 → 3×2.
        assert_eq!(net.output_shape(), [2, 3, 2]);
        let x: Vec<f32> = (0..3 * net.in_len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let y = net.predict(&x, 3);
        for n in 0..3 {
            let want = reference(
                &net,
                &f64s(&net.params),
                &f64s(&x[n * net.in_len()..(n + 1) * net.in_len()]),
            );
            for (a, b) in y[n * 12..(n + 1) * 12].iter().zip(&want) {
                assert!((f64::from(*a) - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
        assert!(y.iter().any(|v| *v > 0.0));
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = Pcg64::seed_from_u64(2);
        let net = net(&mut rng);
        let batch = 2;
        let x: Vec<f32> = (0..batch * net.in_len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let r: Vec<f32> = (0..batch * net.out_len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        // L = Σ r·y: dL/dy = r, a loss whose gradient is not the output. Central differences
        // of the f64 reference (h = 1e-6: a ReLU kink is almost never crossed) against the
        // f32 passes.
        let n_in = net.in_len();
        let loss = |p: &[f64], x: &[f64]| -> f64 {
            (0..batch)
                .map(|b| {
                    reference(&net, p, &x[b * n_in..(b + 1) * n_in])
                        .iter()
                        .zip(&r[b * net.out_len()..(b + 1) * net.out_len()])
                        .map(|(y, r)| y * f64::from(*r))
                        .sum::<f64>()
                })
                .sum()
        };
        let mut tape = ConvTape::default();
        net.forward(&x, batch, &mut tape);
        let mut grad = vec![0.0; net.params.len()];
        let dx = net.backward(&tape, &r, &mut grad);
        let (p0, x0) = (f64s(&net.params), f64s(&x));
        let h = 1e-6;
        let mut checked = 0;
        for k in 0..net.params.len() {
            let (mut p, mut m) = (p0.clone(), p0.clone());
            p[k] += h;
            m[k] -= h;
            let fd = (loss(&p, &x0) - loss(&m, &x0)) / (2.0 * h);
            assert!(
                (fd - f64::from(grad[k])).abs() < 1e-4 * (1.0 + fd.abs()),
                "param {k}: fd {fd} vs {}",
                grad[k]
            );
            checked += usize::from(grad[k] != 0.0);
        }
        assert!(checked > 60, "only {checked} non-zero gradients");
        for k in 0..x.len() {
            let (mut xp, mut xm) = (x0.clone(), x0.clone());
            xp[k] += h;
            xm[k] -= h;
            let fd = (loss(&p0, &xp) - loss(&p0, &xm)) / (2.0 * h);
            assert!(
                (fd - f64::from(dx[k])).abs() < 1e-4 * (1.0 + fd.abs()),
                "x {k}: fd {fd} vs {}",
                dx[k]
            );
        }
    }

    #[test]
    fn passes_are_deterministic_and_shapes_are_checked() {
        let run = || {
            let mut rng = Pcg64::seed_from_u64(3);
            let net = net(&mut rng);
            let x: Vec<f32> = (0..4 * net.in_len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut tape = ConvTape::default();
            let y = net.forward(&x, 4, &mut tape);
            let mut g = vec![0.0; net.params.len()];
            net.backward(&tape, &y, &mut g);
            (y, g)
        };
        assert_eq!(run(), run());
        let mut rng = Pcg64::seed_from_u64(4);
        let too_big = ConvSpec {
            out_channels: 1,
            kernel: 9,
            stride: 1,
            pad: 0,
        };
        let e = ConvNet::new([1, 4, 4], &[too_big], &mut rng).expect_err("does not fit");
        assert_eq!(e.layer, 0);
        let mut n = net(&mut rng);
        n.params.pop();
        assert!(n.validate().is_err());
    }
}
