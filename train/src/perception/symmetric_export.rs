//! Mirror-symmetric export of a Phantom / VQ-Phantom policy (issue 26, item 4): the exported
//! command satisfies ω(mirror g) = −ω(g) and v(mirror g) = v(g) by construction, whatever PPO
//! learnt, in the model contract the unchanged nodes load (`encoder.onnx` + `decoder.onnx`).
//!
//! With M the mirror of a command (ω negated), g' the grid flipped across the robot's x axis
//! (row `iy` ↔ `cells_y − 1 − iy` in every band) and π = dec ∘ enc the trained policy, the
//! exported policy is
//!
//! ```text
//! π_s(g) = ½ (π(g) + M π(g')),   so   π_s(g') = ½ (π(g') + M π(g)) = M π_s(g).
//! ```
//!
//! The frozen decoder is not equivariant in its latent, so the combination happens on actions:
//!
//! - `encoder.onnx` runs the backbone and the policy head on `g` and on `g'` (an ONNX `Gather`
//!   of the grid's rows reversed) and outputs both: LPC `latent_mean = [z(g), z(g')]` (2M).
//! - `decoder.onnx` is the frozen Stage I decoder applied to each half, block-diagonally
//!   ([`symmetric_decoder`]), its last layer fused with the combination: v = ½(v₁ + v₂),
//!   ω = ½(ω₁ − ω₂).
//!
//! VQ-LPC pairs each codeword with its mirror ([`mirror_matching`]: an involution m of the
//! codes, `dec(c_m(i))` nearest `M dec(c_i)`, each code in one pair). The encoder's logits are
//! `s(g)_i = l(g)_i + l(g')_m(i)` (K, a `Gather` of the mirror branch's), so
//! `s(g')_m(i) = s(g)_i` and the node's argmax on g' is the mirror code of its argmax on g; code
//! i decodes to ½(dec(c_i) + M dec(c_m(i))) (the codebook's rows become `[c_i, c_m(i)]`). The
//! mean of two commands that mirror each other stays where the experts drove (on the bundled
//! codebook, 30 of the 32 paired codes); the means of any two codewords, which a product of the
//! two branches' own choices commands, are outside the experts' support for 123 of the 1,024
//! pairs, and a VQ-Phantom exported that way commanded outside it 28 % of the time in the twin.
//!
//! Only unconditioned decoders: a conditioned one would need the last action mirrored for the
//! second half, and the bundled under-canopy controllers are not conditioned.
use std::path::Path;

use phantom_policy::export::{self, GraphBuilder};
use phantom_policy::keys::tensors;
use phantom_policy::{Dense, GridGeometry, Mlp, ModelContract, Task, Variant};

use super::stage2_encoder::Stage2Backbone;
use crate::controller::Controller;
use crate::nn::Net;

/// Why a symmetric export is refused.
#[derive(Debug, thiserror::Error)]
pub enum SymmetricExportError {
    /// A conditioned decoder (see the module docs).
    #[error("the symmetric export needs an unconditioned decoder (the last action would have to be mirrored for the second branch)")]
    Conditioned,
    /// The decoder does not output (v, ω).
    #[error("the decoder outputs {0} values; the symmetric export combines (v, ω)")]
    NotTwoActions(usize),
    /// Writing a file failed.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// The decoder applied to `[z₁, z₂]` (each half the original latent), returning
/// ½(dec(z₁) + M dec(z₂)): hidden layers block-diagonal, the last fused with the combination.
pub fn symmetric_decoder(dec: &Mlp) -> Result<Mlp, SymmetricExportError> {
    let n = dec.layers.len();
    if dec.out_dim() != 2 {
        return Err(SymmetricExportError::NotTwoActions(dec.out_dim()));
    }
    let layers = dec
        .layers
        .iter()
        .enumerate()
        .map(|(l, d)| {
            let (i, o) = (d.in_dim, d.out_dim);
            if l + 1 < n {
                let mut weight = vec![0.0f32; 4 * i * o];
                for r in 0..o {
                    let src = &d.weight[r * i..(r + 1) * i];
                    weight[r * 2 * i..r * 2 * i + i].copy_from_slice(src);
                    weight[(o + r) * 2 * i + i..(o + r + 1) * 2 * i].copy_from_slice(src);
                }
                Dense {
                    in_dim: 2 * i,
                    out_dim: 2 * o,
                    weight,
                    bias: [d.bias.as_slice(), d.bias.as_slice()].concat(),
                }
            } else {
                // Row 0: ½(w_v·h₁ + w_v·h₂) + b_v; row 1: ½(w_ω·h₁ − w_ω·h₂) (the biases cancel).
                let (wv, ww) = (&d.weight[..i], &d.weight[i..2 * i]);
                let half = |w: &[f32], s: f32| w.iter().map(|x| 0.5 * s * x).collect::<Vec<_>>();
                let weight = [half(wv, 1.0), half(wv, 1.0), half(ww, 1.0), half(ww, -1.0)].concat();
                Dense {
                    in_dim: 2 * i,
                    out_dim: 2,
                    weight,
                    bias: vec![d.bias[0], 0.0],
                }
            }
        })
        .collect();
    Ok(Mlp {
        layers,
        activation: dec.activation,
    })
}

/// The codes' mirror pairing: an involution m (m(m(i)) = i) pairing each code with the one
/// whose command is nearest its mirror, `|dec(c_m(i)) − M dec(c_i)|` in units of the action
/// scale. Greedy over all pairs (a code may be its own mirror: a straight command), nearest
/// first (ties: lower indices first).
pub fn mirror_matching(c: &Controller) -> Vec<usize> {
    let k = c.codebook.len().checked_div(c.latent_dim).unwrap_or(0);
    let actions: Vec<[f32; 2]> = (0..k).map(|i| c.decode_code(i, [0.0; 2])).collect();
    let mut candidates = Vec::with_capacity(k * (k + 1) / 2);
    for i in 0..k {
        for j in i..k {
            let (a, b) = (actions[i], actions[j]);
            candidates.push(((a[0] - b[0]).hypot(a[1] + b[1]), i, j));
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut m = vec![usize::MAX; k];
    for (_, i, j) in candidates {
        if m[i] == usize::MAX && m[j] == usize::MAX {
            m[i] = j;
            m[j] = i;
        }
    }
    m
}

/// The paired codebook: row i is `[c_i, c_m(i)]`.
pub fn mirror_pairs(codebook: &[f32], d: usize, m: &[usize]) -> Vec<f32> {
    m.iter()
        .enumerate()
        .flat_map(|(i, &j)| {
            codebook[i * d..(i + 1) * d]
                .iter()
                .chain(&codebook[j * d..(j + 1) * d])
                .copied()
        })
        .collect()
}

/// The contracts of the symmetric pair: the controller's, with the doubled latent (2M, or the
/// 2D of a paired codeword).
pub fn contracts(c: &Controller, task: Task, grid: Option<GridGeometry>) -> [ModelContract; 2] {
    let mut enc = crate::export::encoder_contract(c, task, grid);
    let mut dec = crate::export::decoder_contract(c);
    for m in [&mut enc, &mut dec] {
        m.latent_dim = Some(2 * c.latent_dim);
    }
    [enc, dec]
}

/// The encoder graph: backbone + `actor` (normalisation baked) on the grid and its mirror;
/// VQ-LPC's logits combined through the codes' mirror pairing `m`.
pub fn encoder_graph(
    backbone: &Stage2Backbone,
    actor: &Net,
    contract: &ModelContract,
    m: &[usize],
) -> Vec<u8> {
    let [c, h, w] = backbone.cnn.trunk.input;
    let mut g = GraphBuilder::new();
    let x = g.input_f32(tensors::OBS, &[1, (c * h * w) as i64]);
    let grid = g.reshape(&x, &[1, c as i64, h as i64, w as i64]);
    let rows: Vec<i64> = (0..h as i64).rev().collect();
    let rows = g.initializer_i64("mirror_rows", &[h as i64], &rows);
    let mirrored = g.gather(&grid, &rows, 2);
    let head = backbone.head_after_trunk(actor);
    let out = actor.out_dim();
    let mut branch = |input: &str| {
        let mut cur = backbone.cnn.trunk_onnx(&mut g, input);
        for (layer, act) in &head {
            cur = g.gemm(&cur, layer);
            if let Some(a) = act {
                cur = g.activation(&cur, *a);
            }
        }
        cur
    };
    let (y, ym) = (branch(&grid), branch(&mirrored));
    match contract.variant {
        Variant::VqLpc => {
            let pairing: Vec<i64> = m.iter().map(|&j| j as i64).collect();
            let pairing = g.initializer_i64("mirror_codes", &[out as i64], &pairing);
            let paired = g.gather(&ym, &pairing, 1);
            let logits = g.add(&y, &paired);
            g.output_f32(&logits, tensors::LOGITS, &[1, out as i64]);
        }
        _ => {
            let z = g.concat(&[&y, &ym], 1);
            g.output_f32(&z, tensors::LATENT_MEAN, &[1, 2 * out as i64]);
        }
    }
    g.contract(contract);
    export::to_bytes(&g.build("phantom_symmetric_encoder"))
}

/// Writes `encoder.onnx` and `decoder.onnx` of the symmetric policy into `dir`.
pub fn write(
    backbone: &Stage2Backbone,
    actor: &Net,
    c: &Controller,
    task: Task,
    grid: Option<GridGeometry>,
    dir: &Path,
) -> Result<(), SymmetricExportError> {
    if c.conditioned {
        return Err(SymmetricExportError::Conditioned);
    }
    let [enc, dec] = contracts(c, task, grid);
    let decoder = symmetric_decoder(&c.decoder.to_mlp())?;
    let vq = c.variant.contract() == Variant::VqLpc;
    let m = if vq { mirror_matching(c) } else { Vec::new() };
    let pairs = vq.then(|| mirror_pairs(&c.codebook, c.latent_dim, &m));
    let path = dir.join("encoder.onnx");
    std::fs::write(&path, encoder_graph(backbone, actor, &enc, &m))
        .map_err(|source| SymmetricExportError::Write { path, source })?;
    let path = dir.join("decoder.onnx");
    export::write(&export::decoder(&decoder, pairs.as_deref(), &dec), &path)
        .map_err(|source| SymmetricExportError::Write { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Variant as CVariant;
    use crate::nn::Act;
    use crate::perception::cnn::RowCnn;
    use crate::perception::stage2_encoder::BackboneMode;
    use phantom_policy::Policy;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    fn controller(variant: CVariant, rng: &mut Pcg64) -> Controller {
        let d = 4;
        Controller {
            variant,
            conditioned: false,
            latent_dim: d,
            codebook: (0..8 * d).map(|_| rng.random_range(-1.0..1.0)).collect(),
            decoder: Net::new(&[d, 16, 16, 2], Act::Tanh, 1.0, rng),
            action_scale: [1.2, 3.1],
            expert_actions: vec![[0.5, 0.0]],
            ood_threshold: 0.1,
        }
    }

    fn mirror(obs: &[f32], ny: usize, nx: usize) -> Vec<f32> {
        let mut out = obs.to_vec();
        for (s, d) in obs.chunks_exact(nx * ny).zip(out.chunks_exact_mut(nx * ny)) {
            for iy in 0..ny {
                d[(ny - 1 - iy) * nx..(ny - iy) * nx].copy_from_slice(&s[iy * nx..(iy + 1) * nx]);
            }
        }
        out
    }

    /// Exports a random backbone + actor on `variant`, loads it as the nodes do and checks it
    /// against the trained policy's formula and the mirror identity.
    fn check(variant: CVariant, mode: BackboneMode) {
        let mut rng = Pcg64::seed_from_u64(11);
        let grid = crate::tasks::training_grid();
        let (nx, ny, bands) = (
            grid.cells_x as usize,
            grid.cells_y as usize,
            grid.height_bands_m.len(),
        );
        let cnn = RowCnn::new([bands, ny, nx], &mut rng).expect("fits");
        let b = Stage2Backbone::new(cnn, mode).expect("backbone");
        let c = controller(variant, &mut rng);
        let out = if variant == CVariant::Lpc { 4 } else { 8 };
        // A large last gain so the heads are far from zero and the test can fail.
        let actor = b.network(16, out, 3.0, &mut rng);
        let dir = tempfile::tempdir().expect("tmp");
        write(&b, &actor, &c, Task::UNDER_CANOPY, None, dir.path()).expect("export");
        let config = crate::eval::probe_config(Task::UNDER_CANOPY, c.variant.contract(), false);
        let mut policy = Policy::load(
            &dir.path().join("encoder.onnx"),
            &dir.path().join("decoder.onnx"),
            &config,
        )
        .expect("the nodes' loader takes it");
        let pairing = mirror_matching(&c);
        let (mut worst_sym, mut worst_ref) = (0.0f32, 0.0f32);
        // The trained policy's own mirror error: large, so the export's is the construction's.
        let mut raw_asymmetry = 0.0f32;
        for _ in 0..20 {
            // Dense on one side, sparse on the other: a grid unlike its mirror, so the two
            // branches differ and the policy turns.
            let g: Vec<f32> = (0..bands * nx * ny)
                .map(|k| {
                    let p = if (k / nx) % ny >= ny / 2 { 0.3 } else { 0.02 };
                    f32::from(u8::from(rng.random_range(0.0..1.0) < p))
                })
                .collect();
            let gm = mirror(&g, ny, nx);
            let a = policy.step(&g, [0.0; 2]).expect("step");
            let am = policy.step(&gm, [0.0; 2]).expect("step");
            worst_sym = worst_sym
                .max((a.omega_rad_s + am.omega_rad_s).abs())
                .max((a.v_m_s - am.v_m_s).abs());
            // The formula, from the Rust networks: ½(π(g) + M π(g')).
            let pi = |x: &[f32]| -> [f32; 2] {
                let y = actor.predict(&b.features(x, 1), 1);
                match variant {
                    CVariant::Lpc => c.decode(&y, [0.0; 2]),
                    CVariant::VqLpc => {
                        let k = (0..y.len()).fold(0, |k, j| if y[j] > y[k] { j } else { k });
                        c.decode_code(k, [0.0; 2])
                    }
                }
            };
            let (p, pm) = (pi(&g), pi(&gm));
            raw_asymmetry = raw_asymmetry.max((p[1] + pm[1]).abs() * 3.1);
            let want = match variant {
                CVariant::Lpc => [0.5 * (p[0] + pm[0]) * 1.2, 0.5 * (p[1] - pm[1]) * 3.1],
                // argmax_i l(g)_i + l(g')_m(i), decoded as the pair's mean.
                CVariant::VqLpc => {
                    let (y, ym) = (
                        actor.predict(&b.features(&g, 1), 1),
                        actor.predict(&b.features(&gm, 1), 1),
                    );
                    let s = |i: usize| y[i] + ym[pairing[i]];
                    let i = (0..y.len()).fold(0, |k, j| if s(j) > s(k) { j } else { k });
                    let (a, b) = (
                        c.decode_code(i, [0.0; 2]),
                        c.decode_code(pairing[i], [0.0; 2]),
                    );
                    [0.5 * (a[0] + b[0]) * 1.2, 0.5 * (a[1] - b[1]) * 3.1]
                }
            };
            worst_ref = worst_ref
                .max((a.v_m_s - want[0]).abs())
                .max((a.omega_rad_s - want[1]).abs());
        }
        assert!(
            worst_sym < 1e-5,
            "{variant:?} {mode:?}: mirror error {worst_sym}"
        );
        assert!(
            worst_ref < 1e-3,
            "{variant:?} {mode:?}: off the formula by {worst_ref}"
        );
        assert!(
            raw_asymmetry > 0.05,
            "{variant:?} {mode:?}: the trained policy is symmetric already ({raw_asymmetry})"
        );
    }

    #[test]
    fn an_exported_phantom_is_mirror_symmetric_and_is_the_trained_policy_averaged() {
        check(CVariant::Lpc, BackboneMode::Frozen);
        check(CVariant::Lpc, BackboneMode::FineTune);
    }

    #[test]
    fn an_exported_vq_phantom_is_mirror_symmetric_and_picks_the_best_mirror_pair() {
        check(CVariant::VqLpc, BackboneMode::Frozen);
    }

    #[test]
    fn the_mirror_matching_is_an_involution_pairing_the_nearest_mirrors() {
        let mut rng = Pcg64::seed_from_u64(5);
        let c = controller(CVariant::VqLpc, &mut rng);
        let m = mirror_matching(&c);
        assert_eq!(m.len(), 8);
        assert!((0..8).all(|i| m[m[i]] == i), "not an involution: {m:?}");
        // The nearest mirror pair of all is matched.
        let a: Vec<[f32; 2]> = (0..8).map(|i| c.decode_code(i, [0.0; 2])).collect();
        let d = |i: usize, j: usize| (a[i][0] - a[j][0]).hypot(a[i][1] + a[j][1]);
        let (mut best, mut bi) = (f32::INFINITY, 0);
        for i in 0..8 {
            for j in i..8 {
                if d(i, j) < best {
                    (best, bi) = (d(i, j), i);
                }
            }
        }
        assert_eq!(d(bi, m[bi]), best);
    }

    #[test]
    fn a_conditioned_decoder_is_refused() {
        let mut rng = Pcg64::seed_from_u64(3);
        let mut c = controller(CVariant::Lpc, &mut rng);
        c.conditioned = true;
        let cnn = RowCnn::new([3, 24, 24], &mut rng).expect("fits");
        let b = Stage2Backbone::new(cnn, BackboneMode::Frozen).expect("backbone");
        let actor = b.network(8, 4, 1.0, &mut rng);
        let dir = tempfile::tempdir().expect("tmp");
        assert!(matches!(
            write(&b, &actor, &c, Task::UNDER_CANOPY, None, dir.path()),
            Err(SymmetricExportError::Conditioned)
        ));
    }
}
