//! The MLP of Stage I and Stage II: parameters, initialisation, Adam and gradient clipping,
//! with its forward and backward passes computed by one of two [`Backend`]s: candle (its
//! matrix products and autodiff, `nn_candle.rs`) or a hand-written single-threaded loop.
//!
//! Both are f32 in a fixed order, so a seed gives bit-identical training on either (candle's
//! matrix products split the output, not the sums, over threads); they differ from each other
//! by rounding only. `benches/nn_vs_candle.rs` times one training step of each, and
//! `benches/stage2_backend.rs` a whole Stage II run, in one run, and print the ratio.
//!
//! Layout: all parameters of one network live in one flat `Vec<f32>` (layer by layer: weight
//! `[out, in]` row-major as `torch.nn.Linear`, then bias), so Adam and gradient clipping are
//! loops over one slice, and export to [`phantom_policy::Mlp`] is a copy.
use phantom_policy::{Activation, Dense, Mlp};
use rand::RngExt;
use rand_pcg::Pcg64;

mod blocked;
mod sparse;
mod tanh;
pub use sparse::{FoldedFirstLayer, Normalization, SparseRows};

/// Nonlinearity between layers (none after the last).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Act {
    /// tanh.
    Tanh,
    /// max(x, 0).
    Relu,
}

/// Which library computes a network's forward and backward passes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// candle-core: its matrix products (multithreaded, `RAYON_NUM_THREADS`) and autodiff.
    Candle,
    /// The hand-written single-threaded loops below (the LPC bundles were trained on it).
    Native,
}

/// A multilayer perceptron with flat parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Net {
    /// Widths `[in, hidden.., out]`.
    pub sizes: Vec<usize>,
    /// Activation between layers.
    pub act: Act,
    /// All parameters, layer by layer (weight then bias).
    pub params: Vec<f32>,
    /// Who computes the passes: a run's setting, not part of the network, so not saved (a
    /// loaded network computes natively until told otherwise).
    #[serde(skip, default = "native")]
    pub backend: Backend,
}

fn native() -> Backend {
    Backend::Native
}

/// `--backend candle` on a build without candle.
#[derive(Debug, thiserror::Error)]
#[error("--backend candle: candle is not in this build (an aarch64 target without fp16); use --backend native")]
pub struct BackendUnavailable;

impl Backend {
    /// `phantom train`'s default: candle where this build has it, else native.
    pub const DEFAULT: Backend = if crate::nn_candle::AVAILABLE {
        Backend::Candle
    } else {
        Backend::Native
    };

    /// Whether this build can run it: candle is not built for an aarch64 target without
    /// half-precision arithmetic (the Raspberry Pi's, see train/Cargo.toml).
    pub fn available(self) -> Result<Self, BackendUnavailable> {
        match self {
            Backend::Candle if !crate::nn_candle::AVAILABLE => Err(BackendUnavailable),
            b => Ok(b),
        }
    }
}

/// How a native pass computes tanh: the dense passes with the standard library's (what the
/// bundled LPC models were trained with), the sparse passes with the rational function of
/// `nn/tanh.rs` (a quarter of a sparse Stage II run went into the library's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tanh {
    Libm,
    Rational,
}

/// What the forward pass keeps for the backward pass: natively each layer's input, in candle
/// its graph.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    inputs: Vec<Vec<f32>>,
    batch: usize,
    candle: Option<crate::nn_candle::CandleTape>,
}

pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight independent accumulators so the compiler vectorizes; fixed order, deterministic.
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

pub(crate) fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

impl Net {
    /// PyTorch-default initialisation (uniform ±1/√fan_in) from `rng`; the last layer's weights
    /// are scaled by `last_gain` (CleanRL's small policy-head init).
    pub fn new(sizes: &[usize], act: Act, last_gain: f32, rng: &mut Pcg64) -> Self {
        let mut params = Vec::new();
        let n = sizes.len() - 1;
        for (l, w) in sizes.windows(2).enumerate() {
            let bound = 1.0 / (w[0] as f32).sqrt();
            let gain = if l + 1 == n { last_gain } else { 1.0 };
            params.extend((0..w[0] * w[1]).map(|_| gain * rng.random_range(-bound..bound)));
            params.extend((0..w[1]).map(|_| rng.random_range(-bound..bound) * gain));
        }
        Self {
            sizes: sizes.to_vec(),
            act,
            params,
            backend: Backend::Native,
        }
    }

    /// The same network, its passes computed by `backend`.
    pub fn on(mut self, backend: Backend) -> Self {
        self.backend = backend;
        self
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Rescales the first layer so each input group contributes the same share of its
    /// pre-activation variance at initialisation: a group of `n_g` of the `n` inputs gets
    /// weights × √(n / (G · n_g)) for G groups (inputs are normalised, so a column's share is
    /// its weights' share). Without it the row change's 2 waypoint inputs start at 2/1730 of
    /// the first layer next to the 1,728 grid cells, and PPO never learned to use them
    /// (measured: 0.05–0.18 training success after 480k steps). `groups` are the input
    /// ranges, covering `0..in_dim` in order.
    pub fn balance_input_groups(&mut self, groups: &[std::ops::Range<usize>]) {
        let (i, o) = (self.sizes[0], self.sizes[1]);
        let g = groups.len() as f32;
        for r in groups {
            if r.is_empty() {
                continue;
            }
            let factor = (i as f32 / (g * r.len() as f32)).sqrt();
            for k in 0..o {
                for w in &mut self.params[k * i + r.start..k * i + r.end] {
                    *w *= factor;
                }
            }
        }
    }

    /// The same function of the first `in` inputs, taking `extra` more inputs that it
    /// ignores (zero weights): widens the first layer.
    pub fn with_ignored_inputs(&self, extra: usize) -> Self {
        self.with_inputs_at(0, self.sizes[0] + extra)
    }

    /// The same function of inputs `at..at + in` of a `total`-wide input, ignoring the rest
    /// (zero weights): widens the first layer on both sides.
    pub fn with_inputs_at(&self, at: usize, total: usize) -> Self {
        let (i, o) = (self.sizes[0], self.sizes[1]);
        assert!(at + i <= total, "inputs {at}..{} of {total}", at + i);
        let mut params = Vec::with_capacity(self.params.len() + (total - i) * o);
        for k in 0..o {
            params.extend(std::iter::repeat_n(0.0, at));
            params.extend_from_slice(&self.params[k * i..(k + 1) * i]);
            params.extend(std::iter::repeat_n(0.0, total - at - i));
        }
        params.extend_from_slice(&self.params[i * o..]);
        let mut sizes = self.sizes.clone();
        sizes[0] = total;
        Self {
            sizes,
            act: self.act,
            params,
            backend: self.backend,
        }
    }

    fn offsets(&self) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
        let mut off = 0;
        self.sizes.windows(2).map(move |w| {
            let o = off;
            off += w[0] * w[1] + w[1];
            (o, w[0], w[1])
        })
    }

    /// The layer at `off` of [`offsets`](Self::offsets), `i` inputs, `o` outputs.
    fn layer(&self, off: usize, i: usize, o: usize) -> blocked::Layer<'_> {
        blocked::Layer {
            w: &self.params[off..off + i * o],
            b: &self.params[off + i * o..off + i * o + o],
            i,
            o,
        }
    }

    /// Forward pass of `batch` rows of `x` (`[batch, in]` row-major) → `[batch, out]`, recording
    /// what backward needs in `tape`.
    pub fn forward(&self, x: &[f32], batch: usize, tape: &mut Tape) -> Vec<f32> {
        tape.inputs.clear();
        tape.batch = batch;
        tape.candle = None;
        if self.backend == Backend::Candle {
            let (y, graph) = crate::nn_candle::forward(self, x, batch);
            tape.candle = Some(graph);
            return y;
        }
        self.forward_layers(x.to_vec(), 0, batch, tape, Tanh::Libm)
    }

    /// The native passes of layers `from..` on their input `cur` (`[batch, in]`), each
    /// layer's input pushed onto `tape`, tanh computed as `tanh` says.
    fn forward_layers(
        &self,
        mut cur: Vec<f32>,
        from: usize,
        batch: usize,
        tape: &mut Tape,
        tanh: Tanh,
    ) -> Vec<f32> {
        let layers = self.sizes.len() - 1;
        for (l, (off, i, o)) in self.offsets().enumerate().skip(from) {
            let mut y = self.layer(off, i, o).forward(&cur, batch);
            if l + 1 < layers {
                self.activate(&mut y, tanh);
            }
            tape.inputs.push(std::mem::replace(&mut cur, y));
        }
        cur
    }

    /// The activation, in place.
    fn activate(&self, y: &mut [f32], tanh: Tanh) {
        match (self.act, tanh) {
            (Act::Tanh, Tanh::Libm) => y.iter_mut().for_each(|v| *v = v.tanh()),
            (Act::Tanh, Tanh::Rational) => tanh::tanh_in_place(y),
            (Act::Relu, _) => y.iter_mut().for_each(|v| *v = v.max(0.0)),
        }
    }

    /// Forward without a tape (inference).
    pub fn predict(&self, x: &[f32], batch: usize) -> Vec<f32> {
        match self.backend {
            Backend::Candle => crate::nn_candle::predict(self, x, batch),
            Backend::Native => self.forward(x, batch, &mut Tape::default()),
        }
    }

    /// Backward pass: given dL/dy (`[batch, out]`), accumulates dL/dθ into `grad` (same layout
    /// as `params`) and returns dL/dx (`[batch, in]`).
    pub fn backward(&self, tape: &Tape, dy: &[f32], grad: &mut [f32]) -> Vec<f32> {
        if let Some(graph) = &tape.candle {
            return crate::nn_candle::backward(self, graph, dy, grad);
        }
        self.backward_layers(tape, 0, dy.to_vec(), grad)
    }

    /// The native backward pass through layers `down_to..` (last first), from dL/dy `d`:
    /// accumulates their dL/dθ into `grad` and returns dL/d(input of layer `down_to`).
    fn backward_layers(
        &self,
        tape: &Tape,
        down_to: usize,
        mut d: Vec<f32>,
        grad: &mut [f32],
    ) -> Vec<f32> {
        let batch = tape.batch;
        let offs: Vec<_> = self.offsets().collect();
        for l in (down_to..offs.len()).rev() {
            let (off, i, o) = offs[l];
            let x = &tape.inputs[l];
            let (gw, gb) = grad[off..off + i * o + o].split_at_mut(i * o);
            let mut dx = self.layer(off, i, o).backward(x, &d, batch, gw, gb);
            if l > 0 {
                // x of this layer is the activation of the previous one: chain through it.
                match self.act {
                    Act::Tanh => dx.iter_mut().zip(x).for_each(|(g, y)| *g *= 1.0 - y * y),
                    Act::Relu => dx.iter_mut().zip(x).for_each(|(g, y)| {
                        if *y <= 0.0 {
                            *g = 0.0
                        }
                    }),
                }
            }
            d = dx;
        }
        d
    }

    /// The network as a [`phantom_policy::Mlp`] for export.
    pub fn to_mlp(&self) -> Mlp {
        let layers = self
            .offsets()
            .map(|(off, i, o)| Dense {
                in_dim: i,
                out_dim: o,
                weight: self.params[off..off + i * o].to_vec(),
                bias: self.params[off + i * o..off + i * o + o].to_vec(),
            })
            .collect();
        Mlp {
            layers,
            activation: match self.act {
                Act::Tanh => Activation::Tanh,
                Act::Relu => Activation::Relu,
            },
        }
    }

    /// Bakes an input normalisation x̂ = (x − mean) / std into the first layer:
    /// W' = W / std (per input column), b' = b − W' · mean. Exact up to rounding.
    pub fn with_input_normalization(&self, mean: &[f32], std: &[f32]) -> Net {
        let mut n = self.clone();
        let (i, o) = (self.sizes[0], self.sizes[1]);
        for k in 0..o {
            let mut shift = 0.0f64;
            for j in 0..i {
                let w = self.params[k * i + j] / std[j];
                n.params[k * i + j] = w;
                shift += f64::from(w) * f64::from(mean[j]);
            }
            n.params[i * o + k] = (f64::from(self.params[i * o + k]) - shift) as f32;
        }
        n
    }
}

/// Adam (Kingma & Ba) over one flat parameter slice.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
    /// Learning rate (may be annealed between steps).
    pub lr: f32,
}

impl Adam {
    /// Zeroed moments for `n` parameters.
    pub fn new(n: usize, lr: f32) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
            lr,
        }
    }

    /// Parameters it holds moments for.
    pub fn size(&self) -> usize {
        self.m.len()
    }

    /// θ ← θ − lr · m̂ / (√v̂ + ε), β = (0.9, 0.999), ε = 1e-8 (PyTorch's; CleanRL uses 1e-5).
    pub fn step(&mut self, params: &mut [f32], grad: &[f32], eps: f32) {
        self.t += 1;
        let (b1, b2) = (0.9f32, 0.999f32);
        let c1 = 1.0 - b1.powi(self.t);
        let c2 = 1.0 - b2.powi(self.t);
        let lr = self.lr;
        assert_eq!(grad.len(), params.len(), "one gradient per parameter");
        // Zipped rather than indexed: no bounds checks, so the loop vectorises.
        let moments = self.m.iter_mut().zip(&mut self.v);
        for ((p, g), (m, v)) in params.iter_mut().zip(grad).zip(moments) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= lr * (*m / c1) / ((*v / c2).sqrt() + eps);
        }
    }
}

/// Scales every gradient so their joint L2 norm is at most `max_norm`; returns the norm before.
pub fn clip_grad_norm(grads: &mut [&mut Vec<f32>], max_norm: f32) -> f32 {
    let sq: f64 = grads
        .iter()
        .flat_map(|g| g.iter())
        .map(|g| f64::from(*g) * f64::from(*g))
        .sum();
    let norm = sq.sqrt() as f32;
    if norm > max_norm {
        let s = max_norm / (norm + 1e-6);
        grads
            .iter_mut()
            .for_each(|g| g.iter_mut().for_each(|v| *v *= s));
    }
    norm
}

#[cfg(test)]
mod tests {

    #[test]
    fn balanced_input_groups_start_with_equal_shares_of_the_first_layer() {
        let mut rng = Pcg64::seed_from_u64(4);
        let mut net = Net::new(&[1730, 64, 2], Act::Tanh, 1.0, &mut rng);
        let before = net.params.clone();
        let groups = [0..1728, 1728..1730];
        net.balance_input_groups(&groups);
        let share = |r: &std::ops::Range<usize>| -> f32 {
            (0..64)
                .map(|k| {
                    net.params[k * 1730 + r.start..k * 1730 + r.end]
                        .iter()
                        .map(|w| w * w)
                        .sum::<f32>()
                })
                .sum()
        };
        let (grid, wp) = (share(&groups[0]), share(&groups[1]));
        let ratio = wp / grid;
        assert!((0.8..1.25).contains(&ratio), "waypoint/grid share {ratio}");
        // Only the first layer's weights change.
        let first = 1730 * 64;
        assert_eq!(net.params[first..], before[first..]);
    }

    #[test]
    fn ignored_inputs_change_nothing() {
        let mut rng = Pcg64::seed_from_u64(2);
        let net = Net::new(&[3, 8, 2], Act::Tanh, 1.0, &mut rng);
        let wide = net.with_ignored_inputs(2);
        for x in [[0.3f32, -1.0, 2.0], [0.0, 0.5, -0.25]] {
            let want = net.predict(&x, 1);
            for extra in [[0.0f32, 0.0], [5.0, -3.0]] {
                let xw: Vec<f32> = x.iter().chain(&extra).copied().collect();
                assert_eq!(wide.predict(&xw, 1), want);
                // Ignored inputs before and after.
                let around = net.with_inputs_at(2, 6);
                let xa: Vec<f32> = extra.iter().chain(&x).chain(&[7.0]).copied().collect();
                assert_eq!(around.predict(&xa, 1), want);
            }
        }
    }

    use super::*;
    use rand::SeedableRng;

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = Pcg64::seed_from_u64(3);
        for act in [Act::Tanh, Act::Relu] {
            let net = Net::new(&[5, 7, 3], act, 1.0, &mut rng);
            let x: Vec<f32> = (0..10).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut tape = Tape::default();
            let y = net.forward(&x, 2, &mut tape);
            // L = Σ y²/2 → dL/dy = y.
            let mut grad = vec![0.0; net.params.len()];
            net.backward(&tape, &y, &mut grad);
            let loss = |n: &Net| {
                n.predict(&x, 2)
                    .iter()
                    .map(|v| f64::from(*v).powi(2) / 2.0)
                    .sum::<f64>()
            };
            for k in [0, 4, 20, 38, 40, net.params.len() - 1] {
                let mut p = net.clone();
                p.params[k] += 1e-3;
                let mut m = net.clone();
                m.params[k] -= 1e-3;
                let fd = (loss(&p) - loss(&m)) / 2e-3;
                assert!(
                    (fd - f64::from(grad[k])).abs() < 2e-3,
                    "{act:?} param {k}: fd {fd} vs {}",
                    grad[k]
                );
            }
        }
    }

    /// Candle's forward and autodiff against the hand-written loops, on the shapes Stage I
    /// and Stage II train (a wide grid-like input included) and a loss whose dL/dy is not the
    /// output itself: outputs, every parameter's gradient and dL/dx within rounding.
    #[cfg(any(not(target_arch = "aarch64"), target_feature = "fp16"))]
    #[test]
    fn candle_backend_matches_the_native_passes() {
        let mut rng = Pcg64::seed_from_u64(5);
        for (sizes, act, batch) in [
            (vec![16, 128, 128, 8], Act::Tanh, 64),
            (vec![6, 32, 2], Act::Relu, 7),
            (vec![300, 64, 64, 4], Act::Tanh, 33),
        ] {
            let native = Net::new(&sizes, act, 0.5, &mut rng);
            let candle = native.clone().on(Backend::Candle);
            let x: Vec<f32> = (0..batch * sizes[0])
                .map(|_| rng.random_range(-2.0..2.0))
                .collect();
            let dy: Vec<f32> = (0..batch * sizes[sizes.len() - 1])
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let (mut tn, mut tc) = (Tape::default(), Tape::default());
            let yn = native.forward(&x, batch, &mut tn);
            let yc = candle.forward(&x, batch, &mut tc);
            assert_eq!(
                candle.predict(&x, batch),
                yc,
                "{sizes:?}: predict = forward"
            );
            let close = |a: &[f32], b: &[f32], what: &str| {
                assert_eq!(a.len(), b.len());
                let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
                for (k, (a, b)) in a.iter().zip(b).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-5 * scale,
                        "{sizes:?} {what}[{k}]: native {a}, candle {b} (scale {scale})"
                    );
                }
            };
            close(&yn, &yc, "y");
            // Gradients accumulate: start both from the same non-zero buffer.
            let start: Vec<f32> = (0..native.params.len()).map(|k| k as f32 * 1e-4).collect();
            let (mut gn, mut gc) = (start.clone(), start.clone());
            let dxn = native.backward(&tn, &dy, &mut gn);
            let dxc = candle.backward(&tc, &dy, &mut gc);
            assert_ne!(gc, start, "candle accumulated nothing");
            close(&gn, &gc, "dθ");
            close(&dxn, &dxc, "dx");
        }
    }

    #[cfg(any(not(target_arch = "aarch64"), target_feature = "fp16"))]
    #[test]
    fn candle_training_steps_are_deterministic() {
        let run = || {
            let mut rng = Pcg64::seed_from_u64(6);
            let mut net = Net::new(&[40, 64, 64, 3], Act::Tanh, 1.0, &mut rng).on(Backend::Candle);
            let mut opt = Adam::new(net.params.len(), 1e-3);
            let x: Vec<f32> = (0..256 * 40).map(|_| rng.random_range(-1.0..1.0)).collect();
            for _ in 0..5 {
                let mut tape = Tape::default();
                let y = net.forward(&x, 256, &mut tape);
                let mut g = vec![0.0; net.params.len()];
                net.backward(&tape, &y, &mut g);
                opt.step(&mut net.params, &g, 1e-8);
            }
            net.params
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn the_backend_is_a_setting_not_saved_with_the_network() {
        let mut rng = Pcg64::seed_from_u64(7);
        let net = Net::new(&[3, 4, 2], Act::Tanh, 1.0, &mut rng).on(Backend::Candle);
        let json = serde_json::to_string(&net).expect("serialize");
        assert!(!json.contains("backend"), "{json}");
        let back: Net = serde_json::from_str(&json).expect("deserialize");
        assert_eq!(back.backend, Backend::Native);
        assert_eq!(back.params, net.params);
    }

    #[test]
    fn baked_normalization_equals_normalizing_the_input() {
        let mut rng = Pcg64::seed_from_u64(4);
        let net = Net::new(&[3, 8, 2], Act::Tanh, 1.0, &mut rng);
        let (mean, std) = ([0.5f32, -1.0, 2.0], [2.0f32, 0.5, 1.5]);
        let x = [1.0f32, 0.3, -0.7];
        let xn: Vec<f32> = (0..3).map(|j| (x[j] - mean[j]) / std[j]).collect();
        let a = net.predict(&xn, 1);
        let b = net.with_input_normalization(&mean, &std).predict(&x, 1);
        for (a, b) in a.iter().zip(&b) {
            assert!((a - b).abs() < 1e-5);
        }
    }
}
