//! MLP weights in PyTorch's layout, a seeded initialiser and a plain-Rust forward pass.
//!
//! The forward pass is the reference the tract runtime is tested against, and what training
//! export can use to check its own files: y = W x + b per layer (W is `[out, in]` row-major, as
//! `torch.nn.Linear.weight`), the activation between layers and none after the last.

/// Nonlinearity between MLP layers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// max(x, 0).
    Relu,
    /// tanh(x).
    Tanh,
    /// x if x > 0 else α (eˣ − 1); rsl_rl's default for Isaac Lab policies.
    Elu {
        /// α.
        alpha: f32,
    },
}

impl Activation {
    /// Applies the activation to one value.
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::Tanh => x.tanh(),
            Activation::Elu { alpha } => {
                if x > 0.0 {
                    x
                } else {
                    alpha * x.exp_m1()
                }
            }
        }
    }
}

/// One fully connected layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Input width.
    pub in_dim: usize,
    /// Output width.
    pub out_dim: usize,
    /// `[out_dim, in_dim]`, row-major.
    pub weight: Vec<f32>,
    /// `[out_dim]`.
    pub bias: Vec<f32>,
}

impl Dense {
    /// y = W x + b, accumulated in f64 so the reference is not the noisier side of a comparison.
    pub fn forward(&self, x: &[f32], y: &mut Vec<f32>) {
        y.clear();
        for o in 0..self.out_dim {
            let row = &self.weight[o * self.in_dim..(o + 1) * self.in_dim];
            let acc: f64 = row
                .iter()
                .zip(x)
                .map(|(w, x)| f64::from(*w) * f64::from(*x))
                .sum();
            y.push((acc + f64::from(self.bias[o])) as f32);
        }
    }
}

/// A stack of dense layers with one activation between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Dense>,
    /// Applied after every layer but the last.
    pub activation: Activation,
}

impl Mlp {
    /// Random weights for widths `sizes` (`[in, hidden.., out]`), uniform in ±1/√fan_in like
    /// PyTorch's default init, from a seeded SplitMix64 stream: same seed, same weights.
    pub fn random(sizes: &[usize], activation: Activation, seed: u64) -> Mlp {
        let mut rng = SplitMix64::new(seed);
        let layers = sizes
            .windows(2)
            .map(|w| {
                let (i, o) = (w[0], w[1]);
                let bound = 1.0 / (i.max(1) as f32).sqrt();
                Dense {
                    in_dim: i,
                    out_dim: o,
                    weight: (0..i * o).map(|_| rng.uniform(-bound, bound)).collect(),
                    bias: (0..o).map(|_| rng.uniform(-bound, bound)).collect(),
                }
            })
            .collect();
        Mlp { layers, activation }
    }

    /// Input width (0 for an empty MLP).
    pub fn in_dim(&self) -> usize {
        self.layers.first().map_or(0, |l| l.in_dim)
    }

    /// Output width (0 for an empty MLP).
    pub fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out_dim)
    }

    /// Reference forward pass.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut cur = x.to_vec();
        let mut next = Vec::new();
        for (i, layer) in self.layers.iter().enumerate() {
            layer.forward(&cur, &mut next);
            if i + 1 < self.layers.len() {
                next.iter_mut().for_each(|v| *v = self.activation.apply(*v));
            }
            std::mem::swap(&mut cur, &mut next);
        }
        cur
    }
}

/// SplitMix64 (Steele et al. 2014): tiny, seedable, good enough for test weights and inputs.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A stream from `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        // 24 random bits: exactly representable in f32.
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_matches_hand_computation() {
        let mlp = Mlp {
            layers: vec![
                Dense {
                    in_dim: 2,
                    out_dim: 2,
                    weight: vec![1.0, -1.0, 0.5, 2.0],
                    bias: vec![0.0, -3.0],
                },
                Dense {
                    in_dim: 2,
                    out_dim: 1,
                    weight: vec![2.0, 1.0],
                    bias: vec![0.25],
                },
            ],
            activation: Activation::Relu,
        };
        // h = relu([1-2, 0.5+4-3]) = [0, 1.5]; y = 0 + 1.5 + 0.25
        assert_eq!(mlp.forward(&[1.0, 2.0]), vec![1.75]);
    }

    #[test]
    fn same_seed_same_weights() {
        let a = Mlp::random(&[4, 3, 2], Activation::Tanh, 7);
        let b = Mlp::random(&[4, 3, 2], Activation::Tanh, 7);
        let c = Mlp::random(&[4, 3, 2], Activation::Tanh, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
