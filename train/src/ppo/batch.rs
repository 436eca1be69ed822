//! How a batch of observation rows reaches the actor and the critic (`--first-layer`):
//! normalised dense rows through the network's backend, or the raw rows' nonzero entries with
//! the normalisation inside the first layer (`nn::SparseRows`, the same function in a
//! fraction of the arithmetic on an occupancy grid).
use crate::nn::{FoldedFirstLayer, Net, Normalization, SparseRows, Tape};

/// How the first layer of Stage II's networks reads its input.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum FirstLayer {
    /// Over the raw rows' nonzero entries, normalised inside the layer, on the hand-written
    /// passes (whatever `--backend` says): the grid tasks' observation is mostly empty cells.
    Sparse,
    /// Over the normalised dense rows, through `--backend`.
    Dense,
}

/// The running normalisation of one network's input, as f32: the observation's, then (the
/// critic's privileged extras) the identity.
#[derive(Debug, Clone)]
pub struct InputNorm {
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl InputNorm {
    /// The observation's `(mean, std)` followed by `extra` unnormalised inputs.
    pub fn new((mean, std): (Vec<f32>, Vec<f32>), extra: usize) -> Self {
        let (mut mean, mut std) = (mean, std);
        mean.extend(std::iter::repeat_n(0.0, extra));
        std.extend(std::iter::repeat_n(1.0, extra));
        Self { mean, std }
    }

    fn as_normalization(&self) -> Normalization<'_> {
        Normalization {
            mean: &self.mean,
            std: &self.std,
        }
    }

    fn dim(&self) -> usize {
        self.mean.len()
    }
}

/// One network's input rows, prepared once and gathered per minibatch.
#[derive(Debug, Clone)]
pub enum Batch {
    /// Normalised rows `[rows, dim]`.
    Dense { x: Vec<f32>, rows: usize },
    /// The raw rows' nonzero entries.
    Sparse(SparseRows),
}

impl Batch {
    /// `raw` (`[rows, norm.dim()]`, unnormalised) for a first layer of kind `first`.
    pub fn new(first: FirstLayer, raw: &[f32], norm: &InputNorm) -> Self {
        let dim = norm.dim();
        match first {
            FirstLayer::Sparse => Batch::Sparse(SparseRows::from_dense(raw, dim)),
            FirstLayer::Dense => {
                let mut x = raw.to_vec();
                x.iter_mut()
                    .enumerate()
                    .for_each(|(j, v)| *v = (*v - norm.mean[j % dim]) / norm.std[j % dim]);
                Batch::Dense {
                    rows: raw.len() / dim.max(1),
                    x,
                }
            }
        }
    }

    /// The rows `rows`, in that order.
    pub fn gather(&self, rows: &[usize]) -> Self {
        match self {
            Batch::Dense { x, rows: n } => {
                let dim = x.len() / (*n).max(1);
                Batch::Dense {
                    x: rows
                        .iter()
                        .flat_map(|&r| x[r * dim..(r + 1) * dim].iter().copied())
                        .collect(),
                    rows: rows.len(),
                }
            }
            Batch::Sparse(s) => Batch::Sparse(s.gather(rows)),
        }
    }

    /// `net` on these rows, recording its tape.
    pub fn forward(&self, net: &Net, norm: &InputNorm, tape: &mut Tape) -> Vec<f32> {
        match self {
            Batch::Dense { x, rows } => net.forward(x, *rows, tape),
            Batch::Sparse(s) => net.forward_sparse(s, norm.as_normalization(), tape),
        }
    }

    /// `net` on these rows, no tape.
    pub fn predict(&self, net: &Net, norm: &InputNorm) -> Vec<f32> {
        match self {
            Batch::Dense { x, rows } => net.predict(x, *rows),
            Batch::Sparse(s) => net.predict_sparse(s, norm.as_normalization()),
        }
    }

    /// Accumulates dL/dθ of the pass [`forward`](Self::forward) recorded into `grad`.
    pub fn backward(&self, net: &Net, norm: &InputNorm, tape: &Tape, dy: &[f32], grad: &mut [f32]) {
        match self {
            Batch::Dense { .. } => {
                net.backward(tape, dy, grad);
            }
            Batch::Sparse(s) => net.backward_sparse(tape, s, norm.as_normalization(), dy, grad),
        }
    }
}

/// A network's inference on raw rows while neither it nor its normalisation changes (a
/// rollout's steps): a sparse first layer is folded with the normalisation once, not per
/// call. The same outputs as [`Batch::predict`], bit for bit.
#[derive(Debug)]
pub struct Frozen<'a> {
    net: &'a Net,
    norm: &'a InputNorm,
    /// `Some` for a sparse first layer.
    folded: Option<FoldedFirstLayer>,
}

impl<'a> Frozen<'a> {
    /// `net` on rows normalised by `norm`, its first layer of kind `first`.
    pub fn new(first: FirstLayer, net: &'a Net, norm: &'a InputNorm) -> Self {
        let folded =
            (first == FirstLayer::Sparse).then(|| net.fold_first_layer(norm.as_normalization()));
        Self { net, norm, folded }
    }

    /// The network on `raw` (`[rows, norm.dim()]`, unnormalised).
    pub fn predict(&self, raw: &[f32]) -> Vec<f32> {
        match &self.folded {
            Some(f) => self
                .net
                .predict_folded(&SparseRows::from_dense(raw, self.norm.dim()), f),
            None => Batch::new(FirstLayer::Dense, raw, self.norm).predict(self.net, self.norm),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Act;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    #[test]
    fn a_frozen_network_predicts_what_a_batch_does() {
        let mut rng = Pcg64::seed_from_u64(31);
        let (dim, rows) = (40, 7);
        let net = Net::new(&[dim, 16, 16, 3], Act::Tanh, 0.5, &mut rng);
        let raw: Vec<f32> = (0..rows * dim)
            .map(|k| {
                if k % 5 == 0 {
                    rng.random_range(-1.0..1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let mean: Vec<f32> = (0..dim).map(|_| rng.random_range(-0.2..0.2)).collect();
        let var: Vec<f32> = (0..dim).map(|_| rng.random_range(0.5..2.0)).collect();
        let norm = InputNorm::new((mean, var), 0);
        for first in [FirstLayer::Sparse, FirstLayer::Dense] {
            let frozen = Frozen::new(first, &net, &norm);
            let want = Batch::new(first, &raw, &norm).predict(&net, &norm);
            // Twice: the fold is reused.
            for _ in 0..2 {
                assert_eq!(frozen.predict(&raw), want, "{first:?}");
            }
        }
    }
}
