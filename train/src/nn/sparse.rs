//! The passes of a [`Net`] on raw inputs stored by their nonzero entries, with the input
//! normalisation applied inside the first layer.
//!
//! Why: Stage II's grid tasks feed the actor and the critic a 3 × 24 × 24 occupancy grid (plus
//! a few dense inputs), and the first layer's 1,728 × 64 weights are nearly all of a network's
//! arithmetic. A grid is mostly empty (about 6 % of the cells of a training batch are
//! occupied), but its normalised form x̂ = (x − μ) / σ is dense, so the dense passes spend
//! about 15 of 16 multiplications on empty cells. For the first layer
//!
//! ```text
//! y_k = b_k + Σ_j W_kj (x_j − μ_j) / σ_j = c_k + Σ_{j : x_j ≠ 0} W'_jk x_j,
//!     W'_jk = W_kj / σ_j,   c_k = b_k − Σ_j W'_jk μ_j,
//! ```
//!
//! and over a batch of rows r with upstream gradient δ_rk,
//!
//! ```text
//! ∂L/∂W_kj = (1/σ_j) (Σ_r δ_rk x_rj − μ_j Σ_r δ_rk),   ∂L/∂b_k = Σ_r δ_rk,
//! ```
//!
//! whose first sum runs over the nonzero entries only. W' and c are folded once per batch
//! (2 · in · out multiplications), so a batch's first layer costs O(nnz · out + in · out)
//! instead of O(batch · in · out). The function and its gradient are the dense passes' on
//! x̂ (checked in the tests below against them and finite differences); only the rounding
//! differs (the hidden layers' tanh is the rational function of `nn/tanh.rs`, within a few
//! ulps of the library's). The gradient with respect to the input is not formed: nothing
//! upstream of the first layer learns. Everything is summed in a fixed order, so a seed gives
//! the same bytes; the loops are blocked (`nn/blocked.rs`) without changing that order.
//! Within a rollout the network does not change, so its fold is made once
//! ([`Net::fold_first_layer`], [`Net::predict_folded`]).
use super::blocked::{axpys, BLOCK};
use super::{Net, Tanh, Tape};

/// A batch of raw input rows, each stored as its nonzero (column, value) pairs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseRows {
    /// Width of a row.
    dim: usize,
    /// Row r's entries are `cols[starts[r]..starts[r + 1]]`.
    starts: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f32>,
}

impl SparseRows {
    /// The nonzero entries of `rows` dense rows of width `dim` (`x` is `[rows, dim]`
    /// row-major).
    pub fn from_dense(x: &[f32], dim: usize) -> Self {
        let mut s = Self {
            dim,
            starts: vec![0],
            ..Self::default()
        };
        for row in x.chunks_exact(dim) {
            s.push_row(row);
        }
        s
    }

    /// Appends one dense row (of width `dim`).
    pub fn push_row(&mut self, row: &[f32]) {
        debug_assert_eq!(row.len(), self.dim);
        // Eight at a time, an empty eight skipped at one (vectorised) test: most of a grid
        // row is empty cells.
        for (c, chunk) in row.chunks(8).enumerate() {
            if !chunk.iter().fold(false, |any, v| any | (*v != 0.0)) {
                continue;
            }
            for (l, v) in chunk.iter().enumerate() {
                if *v != 0.0 {
                    self.cols.push((c * 8 + l) as u32);
                    self.vals.push(*v);
                }
            }
        }
        self.starts.push(self.cols.len());
    }

    /// The rows `rows` of `self`, in that order.
    pub fn gather(&self, rows: &[usize]) -> Self {
        let mut s = Self {
            dim: self.dim,
            starts: Vec::with_capacity(rows.len() + 1),
            ..Self::default()
        };
        s.starts.push(0);
        for &r in rows {
            let (a, b) = (self.starts[r], self.starts[r + 1]);
            s.cols.extend_from_slice(&self.cols[a..b]);
            s.vals.extend_from_slice(&self.vals[a..b]);
            s.starts.push(s.cols.len());
        }
        s
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Width of a row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Nonzero entries held (over all rows).
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    /// The same entries by column: column j's (row, value) pairs, rows in order.
    fn columns(&self) -> Columns {
        let mut starts = vec![0usize; self.dim + 1];
        for &j in &self.cols {
            starts[j as usize + 1] += 1;
        }
        for j in 0..self.dim {
            starts[j + 1] += starts[j];
        }
        let mut next = starts.clone();
        let mut entries = vec![(0u32, 0.0f32); self.cols.len()];
        for r in 0..self.len() {
            for (j, v) in self.row(r) {
                entries[next[j]] = (r as u32, v);
                next[j] += 1;
            }
        }
        Columns { starts, entries }
    }

    fn row(&self, r: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let (a, b) = (self.starts[r], self.starts[r + 1]);
        self.cols[a..b]
            .iter()
            .zip(&self.vals[a..b])
            .map(|(j, v)| (*j as usize, *v))
    }
}

/// Rows from which the sparse first layer's forward pass goes column by column (a rollout
/// step's few rows go row by row: the same sums).
const BY_COLUMN_FROM: usize = 64;

/// [`SparseRows`] by column: column j's entries are `entries[starts[j]..starts[j + 1]]`.
struct Columns {
    starts: Vec<usize>,
    entries: Vec<(u32, f32)>,
}

/// The input normalisation x̂ = (x − mean) / std a sparse pass applies inside the first layer.
#[derive(Debug, Clone, Copy)]
pub struct Normalization<'a> {
    /// Per input column.
    pub mean: &'a [f32],
    /// Per input column, > 0.
    pub std: &'a [f32],
}

/// The first layer folded with the normalisation: W' `[in, out]` (a column of W per row, so a
/// nonzero input adds one contiguous row) and c `[out]`. Valid while the network's first layer
/// and the normalisation stay as they were ([`Net::fold_first_layer`]).
#[derive(Debug, Clone)]
pub struct FoldedFirstLayer {
    w: Vec<f32>,
    c: Vec<f32>,
}

fn fold(net: &Net, norm: Normalization<'_>) -> FoldedFirstLayer {
    let (i, o) = (net.sizes[0], net.sizes[1]);
    let (w, b) = net.params[..i * o + o].split_at(i * o);
    let mut wt = vec![0.0f32; i * o];
    let mut shift = vec![0.0f64; o];
    for j in 0..i {
        let (mu, inv) = (f64::from(norm.mean[j]), 1.0 / norm.std[j]);
        let dst = &mut wt[j * o..(j + 1) * o];
        for k in 0..o {
            dst[k] = w[k * i + j] * inv;
            shift[k] += f64::from(dst[k]) * mu;
        }
    }
    let c = b
        .iter()
        .zip(&shift)
        .map(|(b, s)| (f64::from(*b) - s) as f32)
        .collect();
    FoldedFirstLayer { w: wt, c }
}

impl Net {
    /// Forward pass of the raw rows `x`, normalised by `norm` inside the first layer:
    /// [`forward`](Net::forward) of the normalised rows, computed over their nonzero entries.
    /// Always the hand-written passes, whatever the network's backend. Records what
    /// [`backward_sparse`](Net::backward_sparse) needs in `tape`.
    pub fn forward_sparse(
        &self,
        x: &SparseRows,
        norm: Normalization<'_>,
        tape: &mut Tape,
    ) -> Vec<f32> {
        self.forward_folded(x, &self.fold_first_layer(norm), tape)
    }

    /// The first layer folded with `norm`, for [`forward_folded`](Net::forward_folded) and
    /// [`predict_folded`](Net::predict_folded) while neither changes.
    pub fn fold_first_layer(&self, norm: Normalization<'_>) -> FoldedFirstLayer {
        fold(self, norm)
    }

    /// [`forward_sparse`](Net::forward_sparse) with the first layer folded beforehand.
    pub fn forward_folded(
        &self,
        x: &SparseRows,
        folded: &FoldedFirstLayer,
        tape: &mut Tape,
    ) -> Vec<f32> {
        assert_eq!(x.dim(), self.sizes[0], "sparse rows' width");
        let batch = x.len();
        tape.inputs.clear();
        tape.batch = batch;
        tape.candle = None;
        let o = self.sizes[1];
        let mut y = folded.c.repeat(batch);
        if batch >= BY_COLUMN_FROM {
            // Column by column: each row of W' is read once for all the rows that hold its
            // input (from the cache, not from memory once per row), and every row's sum still
            // runs over its entries in column order.
            let columns = x.columns();
            for j in 0..x.dim() {
                let wj = &folded.w[j * o..(j + 1) * o];
                for (r, v) in &columns.entries[columns.starts[j]..columns.starts[j + 1]] {
                    let r = *r as usize;
                    super::axpy(*v, wj, &mut y[r * o..(r + 1) * o]);
                }
            }
        } else {
            for (r, yr) in y.chunks_exact_mut(o).enumerate() {
                for (c, out) in yr.chunks_mut(BLOCK).enumerate() {
                    let k0 = c * BLOCK;
                    axpys(
                        out,
                        x.row(r)
                            .map(|(j, v)| (v, &folded.w[j * o + k0..(j + 1) * o])),
                    );
                }
            }
        }
        // The first layer's input is the sparse rows themselves: nothing to keep for it.
        tape.inputs.push(Vec::new());
        if self.sizes.len() > 2 {
            self.activate(&mut y, Tanh::Rational);
        }
        self.forward_layers(y, 1, batch, tape, Tanh::Rational)
    }

    /// [`forward_folded`](Net::forward_folded) without a tape (inference).
    pub fn predict_folded(&self, x: &SparseRows, folded: &FoldedFirstLayer) -> Vec<f32> {
        self.forward_folded(x, folded, &mut Tape::default())
    }

    /// [`forward_sparse`](Net::forward_sparse) without a tape (inference).
    pub fn predict_sparse(&self, x: &SparseRows, norm: Normalization<'_>) -> Vec<f32> {
        self.forward_sparse(x, norm, &mut Tape::default())
    }

    /// Backward pass of [`forward_sparse`](Net::forward_sparse): given dL/dy (`[batch, out]`),
    /// accumulates dL/dθ into `grad` (same layout as `params`). `x` and `norm` must be the
    /// forward pass's.
    pub fn backward_sparse(
        &self,
        tape: &Tape,
        x: &SparseRows,
        norm: Normalization<'_>,
        dy: &[f32],
        grad: &mut [f32],
    ) {
        let batch = tape.batch;
        assert_eq!(x.len(), batch, "the forward pass's rows");
        // Layers 1.. as the dense pass does; what comes back is dL/d(first layer's output).
        let d = self.backward_layers(tape, 1, dy.to_vec(), grad);
        // The first layer: Σ_r δ_rk x_rj over each column's nonzero entries (rows in order),
        // then the mean's share.
        let (i, o) = (self.sizes[0], self.sizes[1]);
        let mut delta_sum = vec![0.0f32; o];
        let d_from = |r: usize, k0: usize| &d[r * o + k0..(r + 1) * o];
        for (c, out) in delta_sum.chunks_mut(BLOCK).enumerate() {
            axpys(out, (0..batch).map(|r| (1.0, d_from(r, c * BLOCK))));
        }
        let columns = x.columns();
        let (gw, gb) = grad[..i * o + o].split_at_mut(i * o);
        let mut a = vec![0.0f32; o];
        for j in 0..i {
            a.fill(0.0);
            let entries = &columns.entries[columns.starts[j]..columns.starts[j + 1]];
            for (c, out) in a.chunks_mut(BLOCK).enumerate() {
                axpys(
                    out,
                    entries
                        .iter()
                        .map(|(r, v)| (*v, d_from(*r as usize, c * BLOCK))),
                );
            }
            let (mu, inv) = (norm.mean[j], 1.0 / norm.std[j]);
            for k in 0..o {
                gw[k * i + j] += (a[k] - mu * delta_sum[k]) * inv;
            }
        }
        for (g, s) in gb.iter_mut().zip(&delta_sum) {
            *g += s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{axpy, Act};
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    /// Rows like a grid observation: mostly zeros, some ones, a dense tail.
    fn rows(rng: &mut Pcg64, batch: usize, dim: usize) -> Vec<f32> {
        (0..batch * dim)
            .map(|k| {
                if k % dim >= dim - 2 {
                    rng.random_range(-2.0..2.0)
                } else if rng.random_range(0.0..1.0) < 0.1 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// `batch` rows of width `dim` (dense and sparse) and a normalisation's per-column mean
    /// and standard deviation.
    fn case(
        rng: &mut Pcg64,
        batch: usize,
        dim: usize,
    ) -> (Vec<f32>, SparseRows, (Vec<f32>, Vec<f32>)) {
        let x = rows(rng, batch, dim);
        let mean = (0..dim).map(|_| rng.random_range(-0.2..0.3)).collect();
        let std = (0..dim).map(|_| rng.random_range(0.3..2.0)).collect();
        let sparse = SparseRows::from_dense(&x, dim);
        (x, sparse, (mean, std))
    }

    fn normalized(x: &[f32], dim: usize, norm: Normalization<'_>) -> Vec<f32> {
        x.iter()
            .enumerate()
            .map(|(k, v)| (v - norm.mean[k % dim]) / norm.std[k % dim])
            .collect()
    }

    #[test]
    fn sparse_passes_are_the_dense_passes_on_the_normalised_rows() {
        let mut rng = Pcg64::seed_from_u64(11);
        for (sizes, act, batch) in [
            (vec![50, 16, 16, 3], Act::Tanh, 9),
            (vec![30, 8, 2], Act::Relu, 5),
            (vec![12, 4], Act::Tanh, 3),
        ] {
            let dim = sizes[0];
            let net = Net::new(&sizes, act, 0.5, &mut rng);
            let (x, sparse, (mean, std)) = case(&mut rng, batch, dim);
            let norm = Normalization {
                mean: &mean,
                std: &std,
            };
            assert!(sparse.nnz() < x.len() / 3, "the rows are sparse");
            let (mut ts, mut td) = (Tape::default(), Tape::default());
            let ys = net.forward_sparse(&sparse, norm, &mut ts);
            let yd = net.forward(&normalized(&x, dim, norm), batch, &mut td);
            assert_eq!(ys.len(), yd.len());
            for (a, b) in ys.iter().zip(&yd) {
                assert!((a - b).abs() < 1e-5, "{sizes:?}: y {a} vs {b}");
            }
            assert_eq!(net.predict_sparse(&sparse, norm), ys);
            let dy: Vec<f32> = (0..yd.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
            let start: Vec<f32> = (0..net.params.len()).map(|k| k as f32 * 1e-4).collect();
            let (mut gs, mut gd) = (start.clone(), start.clone());
            net.backward_sparse(&ts, &sparse, norm, &dy, &mut gs);
            net.backward(&td, &dy, &mut gd);
            let scale = gd.iter().fold(1e-3f32, |m, g| m.max(g.abs()));
            for (k, (a, b)) in gs.iter().zip(&gd).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-5 * scale,
                    "{sizes:?} dθ[{k}]: sparse {a}, dense {b}"
                );
            }
        }
    }

    #[test]
    fn sparse_gradient_matches_finite_differences() {
        let mut rng = Pcg64::seed_from_u64(12);
        let net = Net::new(&[20, 6, 2], Act::Tanh, 1.0, &mut rng);
        let x = rows(&mut rng, 4, 20);
        let mean: Vec<f32> = (0..20).map(|_| rng.random_range(-0.2..0.3)).collect();
        let std: Vec<f32> = (0..20).map(|_| rng.random_range(0.5..2.0)).collect();
        let norm = Normalization {
            mean: &mean,
            std: &std,
        };
        let sparse = SparseRows::from_dense(&x, 20);
        let mut tape = Tape::default();
        let y = net.forward_sparse(&sparse, norm, &mut tape);
        // L = Σ y²/2 → dL/dy = y.
        let mut grad = vec![0.0; net.params.len()];
        net.backward_sparse(&tape, &sparse, norm, &y, &mut grad);
        let loss = |n: &Net| {
            n.predict_sparse(&sparse, norm)
                .iter()
                .map(|v| f64::from(*v).powi(2) / 2.0)
                .sum::<f64>()
        };
        // First-layer weights of an always-empty and a sometimes-filled column, a bias, and
        // the second layer.
        for k in [0, 7, 19, 60, 120, 125, net.params.len() - 1] {
            let (mut p, mut m) = (net.clone(), net.clone());
            p.params[k] += 1e-3;
            m.params[k] -= 1e-3;
            let fd = (loss(&p) - loss(&m)) / 2e-3;
            assert!(
                (fd - f64::from(grad[k])).abs() < 2e-3,
                "param {k}: fd {fd} vs {}",
                grad[k]
            );
        }
    }

    /// The first layer as the plain loops computed it before the blocked passes: one axpy
    /// per nonzero entry into its output row, and for dL/dW into a dense `[in, out]` sum.
    fn plain_first_layer(
        net: &Net,
        x: &SparseRows,
        norm: Normalization<'_>,
        d: &[f32],
        grad: &mut [f32],
    ) -> Vec<f32> {
        let (i, o) = (net.sizes[0], net.sizes[1]);
        let folded = fold(net, norm);
        let mut y = vec![0.0f32; x.len() * o];
        for r in 0..x.len() {
            let yr = &mut y[r * o..(r + 1) * o];
            yr.copy_from_slice(&folded.c);
            for (j, v) in x.row(r) {
                axpy(v, &folded.w[j * o..(j + 1) * o], yr);
            }
        }
        let mut acc = vec![0.0f32; i * o];
        let mut delta_sum = vec![0.0f32; o];
        for r in 0..x.len() {
            let dr = &d[r * o..(r + 1) * o];
            axpy(1.0, dr, &mut delta_sum);
            for (j, v) in x.row(r) {
                axpy(v, dr, &mut acc[j * o..(j + 1) * o]);
            }
        }
        let (gw, gb) = grad[..i * o + o].split_at_mut(i * o);
        for j in 0..i {
            let (mu, inv) = (norm.mean[j], 1.0 / norm.std[j]);
            for k in 0..o {
                gw[k * i + j] += (acc[j * o + k] - mu * delta_sum[k]) * inv;
            }
        }
        for (g, s) in gb.iter_mut().zip(&delta_sum) {
            *g += s;
        }
        y
    }

    #[test]
    fn blocked_sparse_first_layer_is_the_plain_loops_bit_for_bit() {
        let mut rng = Pcg64::seed_from_u64(13);
        // One layer, so the network's output and gradient are the first layer's; 64 outputs
        // as Stage II's, 70 to leave a remainder of the accumulator block; batches row by row
        // and column by column.
        for (dim, out, batch) in [(300, 64, 33), (300, 64, 200), (50, 70, 9), (1730, 64, 70)] {
            let net = Net::new(&[dim, out], Act::Tanh, 1.0, &mut rng);
            let (_, sparse, (mean, std)) = case(&mut rng, batch, dim);
            let norm = Normalization {
                mean: &mean,
                std: &std,
            };
            let d: Vec<f32> = (0..batch * out)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let start: Vec<f32> = (0..net.params.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let (mut got, mut want) = (start.clone(), start);
            let mut tape = Tape::default();
            let y = net.forward_sparse(&sparse, norm, &mut tape);
            net.backward_sparse(&tape, &sparse, norm, &d, &mut got);
            let y_plain = plain_first_layer(&net, &sparse, norm, &d, &mut want);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&y), bits(&y_plain), "y {dim}→{out} × {batch}");
            assert_eq!(bits(&got), bits(&want), "dθ {dim}→{out} × {batch}");
        }
    }

    #[test]
    fn gathered_rows_are_those_rows() {
        let x = [0.0f32, 1.0, 0.0, 2.0, 0.0, 0.0, 3.0, 0.0, 4.0];
        let s = SparseRows::from_dense(&x, 3);
        assert_eq!((s.len(), s.nnz()), (3, 4));
        let g = s.gather(&[2, 0, 2]);
        assert_eq!(
            g,
            SparseRows::from_dense(&[3.0, 0.0, 4.0, 0.0, 1.0, 0.0, 3.0, 0.0, 4.0], 3)
        );
        assert!(SparseRows::from_dense(&[], 3).is_empty());
    }
}
