//! The native passes' inner loops, blocked for the machine: a dense layer's forward pass takes
//! the dot products of one weight row with [`ROWS`] input rows at once (the weight row loaded
//! once for them), and every sum of scaled rows (a layer's dL/dx, its dL/dW over a tile of
//! rows, the sparse first layer's output) keeps a block of [`BLOCK`] accumulators in registers
//! over its terms instead of loading and storing them for each multiply-add.
//!
//! Each output is still summed in exactly the order of the plain loops ([`dot`]'s eight lanes
//! and their tree, the gradient over the rows in order, zero upstream gradients skipped), so
//! the blocking changes no byte of a run; the tests below compare the blocked passes bit for
//! bit against the plain loops. Only independent sums are interleaved, which floating point
//! does not see.
use super::dot;

/// Input rows whose dot products with one weight row are computed together.
const ROWS: usize = 4;
/// Accumulators kept in registers by [`axpys`] (8 SSE registers).
pub(super) const BLOCK: usize = 32;
/// Rows of a layer's input over which dL/dW is accumulated per output before the next ones
/// (a tile of 64-wide rows stays in the L1 cache while every output row of dL/dW reads it).
const TILE: usize = 32;

/// `out += Σ_t α_t · src_t` over `terms` in order, skipping the terms with α_t = 0: element
/// for element what a loop of [`axpy`](super::axpy)s computes; a full block of [`BLOCK`]
/// stays in registers over the terms. Each `src_t` holds at least `out.len()` values.
#[inline]
pub(super) fn axpys<'a>(out: &mut [f32], terms: impl Iterator<Item = (f32, &'a [f32])>) {
    if out.len() == BLOCK {
        let mut acc = [0.0f32; BLOCK];
        acc.copy_from_slice(out);
        for (a, src) in terms {
            if a != 0.0 {
                for (y, x) in acc.iter_mut().zip(&src[..BLOCK]) {
                    *y += a * x;
                }
            }
        }
        out.copy_from_slice(&acc);
    } else {
        for (a, src) in terms {
            if a != 0.0 {
                super::axpy(a, src, out);
            }
        }
    }
}

/// [`dot`]`(w, x_q)` for each of the [`ROWS`] rows `xs`, each summed exactly as `dot` sums it.
#[inline]
fn dots(w: &[f32], xs: [&[f32]; ROWS]) -> [f32; ROWS] {
    let n = w.len();
    let full = n - n % 8;
    let mut acc = [[0.0f32; 8]; ROWS];
    for m in (0..full).step_by(8) {
        let wc = &w[m..m + 8];
        for (a, x) in acc.iter_mut().zip(&xs) {
            for ((a, w), x) in a.iter_mut().zip(wc).zip(&x[m..m + 8]) {
                *a += w * x;
            }
        }
    }
    std::array::from_fn(|q| {
        let a = &acc[q];
        let mut s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
        for (w, x) in w[full..].iter().zip(&xs[q][full..n]) {
            s += w * x;
        }
        s
    })
}

/// A dense layer's shapes and parameters: weight `[o, i]` row-major, bias `[o]`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Layer<'a> {
    pub w: &'a [f32],
    pub b: &'a [f32],
    pub i: usize,
    pub o: usize,
}

impl Layer<'_> {
    /// y = x Wᵀ + b for the `batch` rows of `x` (`[batch, i]`) → `[batch, o]`, each
    /// y_rk = [`dot`]`(W_k, x_r) + b_k`.
    pub fn forward(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let (i, o) = (self.i, self.o);
        let mut y = vec![0.0f32; batch * o];
        let full = batch - batch % ROWS;
        for r0 in (0..full).step_by(ROWS) {
            let xs: [&[f32]; ROWS] = std::array::from_fn(|q| &x[(r0 + q) * i..(r0 + q + 1) * i]);
            for k in 0..o {
                let s = dots(&self.w[k * i..(k + 1) * i], xs);
                for (q, s) in s.iter().enumerate() {
                    y[(r0 + q) * o + k] = s + self.b[k];
                }
            }
        }
        for r in full..batch {
            let xr = &x[r * i..(r + 1) * i];
            for k in 0..o {
                y[r * o + k] = dot(&self.w[k * i..(k + 1) * i], xr) + self.b[k];
            }
        }
        y
    }

    /// The backward pass of [`forward`](Self::forward) on its input `x` from dL/dy `d`
    /// (`[batch, o]`): accumulates dL/dW into `gw` (`[o, i]`) and dL/db into `gb`, each over
    /// the rows in order, and returns dL/dx (`[batch, i]`, each row summed over the outputs in
    /// order). Zero entries of `d` add nothing.
    pub fn backward(
        &self,
        x: &[f32],
        d: &[f32],
        batch: usize,
        gw: &mut [f32],
        gb: &mut [f32],
    ) -> Vec<f32> {
        let (i, o) = (self.i, self.o);
        let mut dx = vec![0.0f32; batch * i];
        for (r, dxr) in dx.chunks_exact_mut(i).enumerate() {
            let dr = &d[r * o..(r + 1) * o];
            for (c, out) in dxr.chunks_mut(BLOCK).enumerate() {
                let j0 = c * BLOCK;
                axpys(
                    out,
                    dr.iter()
                        .enumerate()
                        .map(|(k, g)| (*g, &self.w[k * i + j0..(k + 1) * i])),
                );
            }
        }
        for r0 in (0..batch).step_by(TILE) {
            let rows = r0..(r0 + TILE).min(batch);
            for k in 0..o {
                for (c, out) in gw[k * i..(k + 1) * i].chunks_mut(BLOCK).enumerate() {
                    let j0 = c * BLOCK;
                    axpys(
                        out,
                        rows.clone()
                            .map(|r| (d[r * o + k], &x[r * i + j0..(r + 1) * i])),
                    );
                }
                for r in rows.clone() {
                    let g = d[r * o + k];
                    if g != 0.0 {
                        gb[k] += g;
                    }
                }
            }
        }
        dx
    }
}

#[cfg(test)]
mod tests {
    use super::super::axpy;
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    /// The plain loops the blocked passes replace (the native passes before them).
    fn plain_forward(l: &Layer<'_>, x: &[f32], batch: usize) -> Vec<f32> {
        let mut y = vec![0.0f32; batch * l.o];
        for r in 0..batch {
            for k in 0..l.o {
                y[r * l.o + k] =
                    dot(&l.w[k * l.i..(k + 1) * l.i], &x[r * l.i..(r + 1) * l.i]) + l.b[k];
            }
        }
        y
    }

    /// `(gw, gb)` accumulate dL/dW and dL/db.
    fn plain_backward(
        l: &Layer<'_>,
        (x, d): (&[f32], &[f32]),
        batch: usize,
        (gw, gb): (&mut [f32], &mut [f32]),
    ) -> Vec<f32> {
        let (i, o) = (l.i, l.o);
        let mut dx = vec![0.0f32; batch * i];
        for r in 0..batch {
            for k in 0..o {
                let g = d[r * o + k];
                if g != 0.0 {
                    axpy(g, &x[r * i..(r + 1) * i], &mut gw[k * i..(k + 1) * i]);
                    axpy(g, &l.w[k * i..(k + 1) * i], &mut dx[r * i..(r + 1) * i]);
                    gb[k] += g;
                }
            }
        }
        dx
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn blocked_layer_passes_are_the_plain_loops_bit_for_bit() {
        let mut rng = Pcg64::seed_from_u64(21);
        // Shapes of Stage II's hidden layers and heads, and ones that leave remainders of
        // every block (rows, lanes, accumulators, tiles).
        for (i, o, batch) in [
            (64, 64, 512),
            (64, 4, 512),
            (64, 1, 37),
            (64, 32, 65),
            (1730, 64, 9),
            (13, 7, 6),
            (40, 33, 3),
            (8, 2, 0),
        ] {
            let mut u =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
            let (w, b, x) = (u(o * i), u(o), u(batch * i));
            // Upstream gradients with zeros in them, as a ReLU's or a clipped surrogate's.
            let d: Vec<f32> = u(batch * o)
                .into_iter()
                .map(|v| if v.abs() < 0.3 { 0.0 } else { v })
                .collect();
            let (gw0, gb0) = (u(o * i), u(o));
            let l = Layer { w: &w, b: &b, i, o };
            assert_eq!(
                bits(&l.forward(&x, batch)),
                bits(&plain_forward(&l, &x, batch)),
                "forward {i}→{o} × {batch}"
            );
            let (mut gw, mut gb) = (gw0.clone(), gb0.clone());
            let (mut pw, mut pb) = (gw0, gb0);
            let dx = l.backward(&x, &d, batch, &mut gw, &mut gb);
            let pdx = plain_backward(&l, (&x, &d), batch, (&mut pw, &mut pb));
            assert_eq!(bits(&dx), bits(&pdx), "dx {i}→{o} × {batch}");
            assert_eq!(bits(&gw), bits(&pw), "dW {i}→{o} × {batch}");
            assert_eq!(bits(&gb), bits(&pb), "db {i}→{o} × {batch}");
        }
    }

    #[test]
    fn axpys_is_a_loop_of_axpys() {
        let mut rng = Pcg64::seed_from_u64(22);
        for n in [BLOCK, 5, BLOCK + 3] {
            let src: Vec<Vec<f32>> = (0..9)
                .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            let alpha: Vec<f32> = (0..9)
                .map(|t| {
                    if t == 4 {
                        0.0
                    } else {
                        rng.random_range(-2.0..2.0)
                    }
                })
                .collect();
            let start: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut want = start.clone();
            for (a, s) in alpha.iter().zip(&src) {
                if *a != 0.0 {
                    axpy(*a, s, &mut want);
                }
            }
            let mut got = start;
            for (c, out) in got.chunks_mut(BLOCK).enumerate() {
                let j0 = c * BLOCK;
                axpys(out, alpha.iter().zip(&src).map(|(a, s)| (*a, &s[j0..])));
            }
            assert_eq!(bits(&got), bits(&want), "n {n}");
        }
    }
}
