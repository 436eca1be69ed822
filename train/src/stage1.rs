//! Stage I: imitation of the experts into a structured latent space (thesis §2.2).
//!
//! Encoder q(z | s^P, s^F) over the proprioceptive state and the robot-centred future reference
//! ([`crate::dataset`]), decoder p(a | z) or, state-conditioned (LLC), p(a | z, a_{t−1}).
//! Actions are learned raw, a / s with s = the action scale (so both axes weigh alike):
//!
//! - LPC, loss (1): ‖a − a*‖² + β · KL(N(μ, σ²) ‖ N(0, I)), z = μ + σ ⊙ ε (reparameterized),
//!   KL = −½ Σ_j (1 + ln σ_j² − μ_j² − σ_j²);
//! - VQ-LPC, loss (2): ‖a − a*‖² + ‖sg[z_e] − e‖² + β_c ‖z_e − sg[e]‖², e the nearest codeword,
//!   the decoder fed e with the straight-through gradient ∂L/∂z_e = ∂L/∂e. Codewords no
//!   sample chose in an epoch are re-seeded at random encoder outputs (dead-code restart).
//!
//! What is done of the thesis' Stage I: behaviour cloning on the demonstration dataset (the
//! thesis rolls the encoder out in the twin on the expert's reference with DR); the DR here is
//! input noise on the proprioceptive part. The Stage II OOD metric checks, as the thesis does,
//! that no dataset aggregation is needed.
use std::path::PathBuf;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::controller::{ood_threshold, Controller, Variant};
use crate::dataset::{self, INPUT_DIM, PAST_ACTIONS};
use crate::nn::{clip_grad_norm, Act, Adam, Net, Tape};

/// `phantom train stage1`: train an LPC or VQ-LPC controller on demonstration bags.
#[derive(Debug, Clone, Parser)]
pub struct Stage1Args {
    /// Demonstration bags (from `phantom sim` or a field `nmpc_expert` recording).
    #[arg(long, num_args = 1.., required = true)]
    pub bags: Vec<PathBuf>,
    /// Output folder: decoder.onnx, controller.json, checkpoint.json, metrics.jsonl.
    #[arg(long)]
    pub out: PathBuf,
    /// Latent space.
    #[arg(long, value_enum, default_value_t = Variant::Lpc)]
    pub variant: Variant,
    /// State-conditioned decoder p(a | z, a_prev).
    #[arg(long, default_value_t = false)]
    pub conditioned: bool,
    /// Latent size M (LPC) or codeword size D (VQ-LPC).
    #[arg(long, default_value_t = 4)]
    pub latent_dim: usize,
    /// Codewords K (VQ-LPC).
    #[arg(long, default_value_t = 32)]
    pub codebook_size: usize,
    /// KL weight β of loss (1).
    #[arg(long, default_value_t = 0.002)]
    pub beta: f32,
    /// Commitment weight β_c of loss (2).
    #[arg(long, default_value_t = 0.25)]
    pub beta_c: f32,
    /// Hidden width of encoder and decoder (two layers each).
    #[arg(long, default_value_t = 128)]
    pub hidden: usize,
    /// Epochs over the dataset.
    #[arg(long, default_value_t = 60)]
    pub epochs: usize,
    /// Minibatch size.
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Gradient clipping (global L2 norm).
    #[arg(long, default_value_t = 1.0)]
    pub max_grad_norm: f32,
    /// Std of the Gaussian noise on the proprioceptive inputs (normalized units): domain
    /// randomization of the state the encoder sees.
    #[arg(long, default_value_t = 0.05)]
    pub state_noise: f32,
    /// Share of samples held out for validation.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Expert actions kept as the OOD support.
    #[arg(long, default_value_t = 4000)]
    pub support_size: usize,
}

/// Final metrics of a Stage I run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Stage1Report {
    /// Samples.
    pub samples: usize,
    /// Episodes.
    pub episodes: usize,
    /// Validation reconstruction MSE (raw action units).
    pub val_recon: f64,
    /// Validation reconstruction RMSE of v, m/s and of ω, rad/s.
    pub val_rmse: [f64; 2],
    /// Codewords in use on validation (VQ-LPC).
    pub codes_used: usize,
    /// OOD share (the `phantom eval` metric) of the decoded posterior on validation: the LPC
    /// mean μ(x), the VQ-LPC nearest codeword.
    pub posterior_ood_rate: f64,
    /// OOD share of the decoder driven from the prior instead: z ~ N(0, I) (LPC) or a
    /// uniformly drawn codeword (VQ-LPC), 4 per validation sample (its a_prev when
    /// conditioned). What Stage II can reach; high when the posterior does not fill the prior
    /// and the decoder extrapolates there.
    pub prior_ood_rate: f64,
    /// LPC: 99th percentile of |μ_j| on validation, per latent dimension (where the posterior
    /// lives).
    pub posterior_mean_abs_p99: Vec<f64>,
    /// LPC: mean posterior σ_j on validation, per latent dimension (≈ 1 where the KL term
    /// collapsed a dimension onto the prior, so the decoder ignores it; the scale Stage II's
    /// initial log-std is chosen against).
    pub posterior_sigma_mean: Vec<f64>,
    /// Wall time, s.
    pub wall_s: f64,
}

struct Model {
    enc: Net,
    dec: Net,
    codebook: Vec<f32>,
}

/// Runs Stage I.
pub fn run(args: &Stage1Args) -> anyhow::Result<Stage1Report> {
    let t0 = std::time::Instant::now();
    println!("stage1 args: {args:?}");
    std::fs::create_dir_all(&args.out)?;
    let ds = dataset::load(&args.bags)?;
    anyhow::ensure!(ds.len() > 10, "only {} samples in the bags", ds.len());
    let n = ds.len();
    // Action scale: the experts' largest |v| and |ω|, rounded up to 0.1.
    let mut scale = [0.1f32; 2];
    for a in ds.actions.chunks_exact(2) {
        for k in 0..2 {
            scale[k] = scale[k].max((a[k].abs() * 10.0).ceil() / 10.0);
        }
    }
    // Input normalisation (training only: this encoder is discarded after Stage I).
    let (mut mean, mut std) = (vec![0.0f64; INPUT_DIM], vec![0.0f64; INPUT_DIM]);
    for x in ds.inputs.chunks_exact(INPUT_DIM) {
        x.iter()
            .enumerate()
            .for_each(|(j, v)| mean[j] += f64::from(*v) / n as f64);
    }
    for x in ds.inputs.chunks_exact(INPUT_DIM) {
        x.iter()
            .enumerate()
            .for_each(|(j, v)| std[j] += (f64::from(*v) - mean[j]).powi(2) / n as f64);
    }
    let std: Vec<f32> = std.iter().map(|v| (v.sqrt() as f32).max(1e-3)).collect();
    let mean: Vec<f32> = mean.iter().map(|v| *v as f32).collect();
    let inputs: Vec<f32> = ds
        .inputs
        .chunks_exact(INPUT_DIM)
        .flat_map(|x| {
            x.iter()
                .enumerate()
                .map(|(j, v)| (v - mean[j]) / std[j])
                .collect::<Vec<_>>()
        })
        .collect();
    let raw = |v: &[f32]| -> Vec<f32> {
        v.chunks_exact(2)
            .flat_map(|a| [a[0] / scale[0], a[1] / scale[1]])
            .collect()
    };
    let targets = raw(&ds.actions);
    let prevs = raw(&ds.prev_actions);

    let mut rng = Pcg64::seed_from_u64(args.seed);
    let mut order: Vec<usize> = (0..n).collect();
    shuffle(&mut order, &mut rng);
    let n_val = ((n as f64) * args.val_fraction) as usize;
    let (val, train) = order.split_at(n_val);
    let (val, mut train) = (val.to_vec(), train.to_vec());

    let (d, h) = (args.latent_dim, args.hidden);
    let vq = args.variant == Variant::VqLpc;
    let enc_out = if vq { d } else { 2 * d };
    let dec_in = d + if args.conditioned { 2 } else { 0 };
    let mut m = Model {
        enc: Net::new(&[INPUT_DIM, h, h, enc_out], Act::Tanh, 1.0, &mut rng),
        dec: Net::new(&[dec_in, h, h, 2], Act::Tanh, 1.0, &mut rng),
        codebook: Vec::new(),
    };
    if vq {
        // Seed the codebook at encoder outputs of random samples.
        let rows: Vec<usize> = (0..args.codebook_size)
            .map(|_| train[rng.random_range(0..train.len())])
            .collect();
        let x = gather(&inputs, INPUT_DIM, &rows);
        m.codebook = m.enc.predict(&x, rows.len());
    }
    let mut opt_enc = Adam::new(m.enc.params.len(), args.lr);
    let mut opt_dec = Adam::new(m.dec.params.len(), args.lr);
    let mut opt_cb = Adam::new(m.codebook.len(), args.lr);
    println!(
        "stage1: {n} samples from {} episodes, action scale {scale:?}, {} train / {} val",
        ds.episodes,
        train.len(),
        val.len()
    );
    let mut metrics = std::fs::File::create(args.out.join("metrics.jsonl"))?;
    let steps_per_epoch = train.len().div_ceil(args.batch_size);
    let pb = ProgressBar::new((args.epochs * steps_per_epoch) as u64);
    pb.set_style(ProgressStyle::with_template(
        "stage1 {bar:40} {pos}/{len} {msg} [{elapsed}<{eta}]",
    )?);
    let mut last_val = (0.0, [0.0; 2], 0);
    for epoch in 0..args.epochs {
        shuffle(&mut train, &mut rng);
        let (mut sum_recon, mut sum_latent, mut used) =
            (0.0f64, 0.0f64, vec![false; args.codebook_size]);
        for rows in train.chunks(args.batch_size) {
            let b = rows.len();
            let mut x = gather(&inputs, INPUT_DIM, rows);
            // DR on the proprioceptive part (past actions and body velocities).
            for r in 0..b {
                for j in 0..2 * PAST_ACTIONS + 2 {
                    let e: f32 = rng.sample(StandardNormal);
                    x[r * INPUT_DIM + j] += args.state_noise * e;
                }
            }
            let y = gather(&targets, 2, rows);
            let ap = gather(&prevs, 2, rows);
            let (mut te, mut td) = (Tape::default(), Tape::default());
            let e_out = m.enc.forward(&x, b, &mut te);
            let mut g_enc = vec![0.0; m.enc.params.len()];
            let mut g_dec = vec![0.0; m.dec.params.len()];
            let mut g_cb = vec![0.0; m.codebook.len()];
            let bf = b as f32;
            // Latent z and what the latent loss contributes to dL/d(encoder output).
            let mut z = vec![0.0f32; b * d];
            let mut d_enc = vec![0.0f32; b * enc_out];
            let mut eps_store = vec![0.0f32; b * d];
            let mut codes = vec![0usize; b];
            for r in 0..b {
                let o = &e_out[r * enc_out..(r + 1) * enc_out];
                if vq {
                    let k = nearest(&m.codebook, d, o);
                    codes[r] = k;
                    used[k] = true;
                    let e = &m.codebook[k * d..(k + 1) * d];
                    for j in 0..d {
                        z[r * d + j] = e[j];
                        let diff = o[j] - e[j];
                        sum_latent += f64::from((1.0 + args.beta_c) * diff * diff) / b as f64;
                        // codebook term ‖sg[z_e] − e‖² → e; commitment β_c ‖z_e − sg[e]‖² → z_e.
                        g_cb[k * d + j] += -2.0 * diff / bf;
                        d_enc[r * enc_out + j] += 2.0 * args.beta_c * diff / bf;
                    }
                } else {
                    for j in 0..d {
                        let (mu, lv) = (o[j], o[d + j].clamp(-10.0, 4.0));
                        let eps: f32 = rng.sample(StandardNormal);
                        eps_store[r * d + j] = eps;
                        z[r * d + j] = mu + (0.5 * lv).exp() * eps;
                        sum_latent += f64::from(-0.5 * (1.0 + lv - mu * mu - lv.exp())) / b as f64;
                        d_enc[r * enc_out + j] += args.beta * mu / bf;
                        d_enc[r * enc_out + d + j] += args.beta * 0.5 * (lv.exp() - 1.0) / bf;
                    }
                }
            }
            let dec_x = decoder_input(&z, &ap, b, d, args.conditioned);
            let a = m.dec.forward(&dec_x, b, &mut td);
            let mut da = vec![0.0f32; b * 2];
            for k in 0..b * 2 {
                let diff = a[k] - y[k];
                sum_recon += f64::from(diff * diff) / b as f64;
                da[k] = 2.0 * diff / bf;
            }
            let dz_in = m.dec.backward(&td, &da, &mut g_dec);
            for r in 0..b {
                for j in 0..d {
                    let g = dz_in[r * dec_in + j];
                    if vq {
                        d_enc[r * enc_out + j] += g; // straight-through
                    } else {
                        let lv = e_out[r * enc_out + d + j].clamp(-10.0, 4.0);
                        d_enc[r * enc_out + j] += g;
                        d_enc[r * enc_out + d + j] +=
                            g * eps_store[r * d + j] * 0.5 * (0.5 * lv).exp();
                    }
                }
            }
            m.enc.backward(&te, &d_enc, &mut g_enc);
            clip_grad_norm(&mut [&mut g_enc, &mut g_dec, &mut g_cb], args.max_grad_norm);
            opt_enc.step(&mut m.enc.params, &g_enc, 1e-8);
            opt_dec.step(&mut m.dec.params, &g_dec, 1e-8);
            if vq {
                opt_cb.step(&mut m.codebook, &g_cb, 1e-8);
            }
            pb.inc(1);
        }
        if vq {
            // Dead-code restart at random encoder outputs.
            for (k, u) in used.iter().enumerate() {
                if !u {
                    let r = train[rng.random_range(0..train.len())];
                    let o = m
                        .enc
                        .predict(&inputs[r * INPUT_DIM..(r + 1) * INPUT_DIM], 1);
                    m.codebook[k * d..(k + 1) * d].copy_from_slice(&o);
                }
            }
        }
        last_val = validate(&m, args, &inputs, &targets, &prevs, &val, scale);
        let line = serde_json::json!({
            "epoch": epoch,
            "losses/recon": sum_recon / steps_per_epoch as f64,
            "losses/latent": sum_latent / steps_per_epoch as f64,
            "losses/val_recon": last_val.0,
            "charts/val_rmse_v": last_val.1[0],
            "charts/val_rmse_omega": last_val.1[1],
            "charts/codes_used": last_val.2,
        });
        use std::io::Write;
        writeln!(metrics, "{line}")?;
        pb.set_message(format!(
            "recon {:.4} val {:.4}",
            sum_recon / steps_per_epoch as f64,
            last_val.0
        ));
    }
    pb.finish();

    // The OOD support: a seeded subsample of the expert actions.
    let mut idx: Vec<usize> = (0..n).collect();
    shuffle(&mut idx, &mut rng);
    let support: Vec<[f32; 2]> = idx
        .iter()
        .take(args.support_size)
        .map(|&i| [ds.actions[2 * i], ds.actions[2 * i + 1]])
        .collect();
    let controller = Controller {
        variant: args.variant,
        conditioned: args.conditioned,
        latent_dim: d,
        codebook: m.codebook.clone(),
        decoder: m.dec.clone(),
        action_scale: scale,
        ood_threshold: ood_threshold(&support, scale),
        expert_actions: support,
    };
    let coverage = latent_coverage(&m, &controller, args, &inputs, &prevs, &val);
    controller.save(&args.out.join("controller.json"))?;
    std::fs::write(
        args.out.join("checkpoint.json"),
        serde_json::to_string(
            &serde_json::json!({"encoder": m.enc, "decoder": m.dec, "codebook": m.codebook, "input_mean": mean, "input_std": std}),
        )?,
    )?;
    crate::export::write_decoder(&controller, &args.out.join("decoder.onnx"))?;
    let report = Stage1Report {
        samples: n,
        episodes: ds.episodes,
        val_recon: last_val.0,
        val_rmse: last_val.1,
        codes_used: last_val.2,
        posterior_ood_rate: coverage.0,
        prior_ood_rate: coverage.1,
        posterior_mean_abs_p99: coverage.2,
        posterior_sigma_mean: coverage.3,
        wall_s: t0.elapsed().as_secs_f64(),
    };
    std::fs::write(
        args.out.join("stage1_report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    println!("stage1 done: {}", serde_json::to_string(&report)?);
    Ok(report)
}

fn validate(
    m: &Model,
    args: &Stage1Args,
    inputs: &[f32],
    targets: &[f32],
    prevs: &[f32],
    val: &[usize],
    scale: [f32; 2],
) -> (f64, [f64; 2], usize) {
    if val.is_empty() {
        return (0.0, [0.0; 2], 0);
    }
    let d = args.latent_dim;
    let b = val.len();
    let x = gather(inputs, INPUT_DIM, val);
    let o = m.enc.predict(&x, b);
    let eo = o.len() / b;
    let mut used = std::collections::BTreeSet::new();
    let mut z = vec![0.0f32; b * d];
    for r in 0..b {
        let or = &o[r * eo..(r + 1) * eo];
        if args.variant == Variant::VqLpc {
            let k = nearest(&m.codebook, d, or);
            used.insert(k);
            z[r * d..(r + 1) * d].copy_from_slice(&m.codebook[k * d..(k + 1) * d]);
        } else {
            z[r * d..(r + 1) * d].copy_from_slice(&or[..d]);
        }
    }
    let a = m.dec.predict(
        &decoder_input(&z, &gather(prevs, 2, val), b, d, args.conditioned),
        b,
    );
    let y = gather(targets, 2, val);
    let (mut mse, mut se) = (0.0f64, [0.0f64; 2]);
    for k in 0..b * 2 {
        let diff = f64::from(a[k] - y[k]);
        mse += diff * diff / b as f64;
        se[k % 2] += (diff * f64::from(scale[k % 2])).powi(2) / b as f64;
    }
    (mse, se.map(f64::sqrt), used.len())
}

/// (posterior OOD rate, prior OOD rate, per-dimension p99 of |μ| and mean σ) on the validation
/// rows, see [`Stage1Report`]. Its own RNG stream, so it changes nothing of the training.
fn latent_coverage(
    m: &Model,
    c: &Controller,
    args: &Stage1Args,
    inputs: &[f32],
    prevs: &[f32],
    val: &[usize],
) -> (f64, f64, Vec<f64>, Vec<f64>) {
    const PRIOR_DRAWS: usize = 4;
    let (d, b) = (args.latent_dim, val.len());
    if b == 0 {
        return (0.0, 0.0, Vec::new(), Vec::new());
    }
    let vq = args.variant == Variant::VqLpc;
    let o = m.enc.predict(&gather(inputs, INPUT_DIM, val), b);
    let eo = o.len() / b;
    let mut rng = Pcg64::seed_from_u64(args.seed ^ 0x00c0_ffee);
    let ood = |raw: [f32; 2]| c.is_ood([raw[0] * c.action_scale[0], raw[1] * c.action_scale[1]]);
    let (mut n_post, mut n_prior) = (0usize, 0usize);
    let mut abs_mu = vec![Vec::with_capacity(b); if vq { 0 } else { d }];
    let mut sigma = vec![0.0f64; if vq { 0 } else { d }];
    for (q, &r) in val.iter().enumerate() {
        let a_prev = [prevs[2 * r], prevs[2 * r + 1]];
        let or = &o[q * eo..(q + 1) * eo];
        let post = if vq {
            c.decode_code(nearest(&m.codebook, d, or), a_prev)
        } else {
            c.decode(&or[..d], a_prev)
        };
        n_post += usize::from(ood(post));
        for _ in 0..PRIOR_DRAWS {
            let prior = if vq {
                c.decode_code(rng.random_range(0..c.codebook_size()), a_prev)
            } else {
                let z: Vec<f32> = (0..d).map(|_| rng.sample(StandardNormal)).collect();
                c.decode(&z, a_prev)
            };
            n_prior += usize::from(ood(prior));
        }
        for (j, v) in abs_mu.iter_mut().enumerate() {
            v.push(f64::from(or[j].abs()));
            sigma[j] += f64::from((0.5 * or[d + j].clamp(-10.0, 4.0)).exp()) / b as f64;
        }
    }
    let p99 = abs_mu
        .into_iter()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            v[((v.len() as f64) * 0.99) as usize]
        })
        .collect();
    (
        n_post as f64 / b as f64,
        n_prior as f64 / (PRIOR_DRAWS * b) as f64,
        p99,
        sigma,
    )
}

fn decoder_input(z: &[f32], a_prev: &[f32], b: usize, d: usize, conditioned: bool) -> Vec<f32> {
    if !conditioned {
        return z.to_vec();
    }
    (0..b)
        .flat_map(|r| {
            z[r * d..(r + 1) * d]
                .iter()
                .chain(&a_prev[r * 2..r * 2 + 2])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Index of the codeword nearest to `x` (squared L2; first on ties).
pub fn nearest(codebook: &[f32], d: usize, x: &[f32]) -> usize {
    let mut best = (0, f32::INFINITY);
    for (k, e) in codebook.chunks_exact(d).enumerate() {
        let dist: f32 = e.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum();
        if dist < best.1 {
            best = (k, dist);
        }
    }
    best.0
}

fn gather(data: &[f32], width: usize, rows: &[usize]) -> Vec<f32> {
    rows.iter()
        .flat_map(|&r| data[r * width..(r + 1) * width].iter().copied())
        .collect()
}

/// Fisher–Yates with the run's RNG (seeded, so reproducible).
pub fn shuffle<T>(v: &mut [T], rng: &mut Pcg64) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}
