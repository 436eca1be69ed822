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
//! Two modes, the same networks, losses and optimiser:
//!
//! - `--mode bc`: behaviour cloning on the recorded samples (the expert's own state and
//!   reference), with noise on the proprioceptive inputs;
//! - `--mode twin`: the thesis' Stage I — the controller drives the twin with domain
//!   randomisation (the robot Stage II drives, randomized by the same task params) from the
//!   expert episodes' frames, seeing its own past actions and body velocities and the expert's
//!   future reference centred in its own frame, and the same loss is taken against the expert's
//!   action a*_t of the frame ([`twin`]).
//!
//! With `--holdout-every N` every N-th episode is held out (validation reconstruction on its
//! samples, and closed-loop imitation: the encoder + decoder driving the twin with DR on its
//! reference). The Stage II OOD metric checks, as the thesis does, that no dataset aggregation
//! is needed.
pub mod twin;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::controller::{ood_threshold, Controller, Variant};
use crate::dataset::{self, INPUT_DIM, PAST_ACTIONS};
use crate::nn::{clip_grad_norm, Act, Adam, Backend, Net, Tape};

/// How Stage I sees the demonstrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage1Mode {
    /// Behaviour cloning on the recorded samples.
    Bc,
    /// The controller drives the twin with DR along the expert episodes (thesis §2.2).
    Twin,
}

/// `phantom train stage1`: train an LPC or VQ-LPC controller on demonstration bags.
#[derive(Debug, Clone, Parser)]
pub struct Stage1Args {
    /// Demonstration bags (from `phantom sim` or a field `nmpc_expert` recording).
    #[arg(long, num_args = 1.., required = true)]
    pub bags: Vec<PathBuf>,
    /// `--mode twin`: twin params file to roll out in (e.g. `phantom sysid --out`'s);
    /// default: the default twin, which the package's `params/twin.yaml` holds.
    #[arg(long)]
    pub twin: Option<PathBuf>,
    /// `--mode twin`: task params file whose `randomization` the twin's episodes draw (wheel
    /// slip, constant force, yaw-rate impulses: the file `stage2 --task-params` reads, so one
    /// file randomizes both stages); default: `train/params/stage2_task.yaml`'s.
    #[arg(long)]
    pub task_params: Option<PathBuf>,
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
    /// Std of the Gaussian noise on the conditioned decoder's last-action input (raw units):
    /// makes p(a | z, a_prev) read the level of a from z rather than copy a_prev, so that a
    /// Stage II policy cannot integrate small codeword steps into actions the experts never
    /// took. 0 = off (the default, as the bundled models).
    #[arg(long, default_value_t = 0.0)]
    pub prev_action_noise: f32,
    /// Share of samples held out for validation.
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Who computes the networks' passes (`nn::Backend`): candle, or the hand-written loops
    /// the LPC bundles were trained on. Same seed and backend → same run.
    #[arg(long, value_enum, default_value_t = Backend::DEFAULT)]
    pub backend: Backend,
    /// Expert actions kept as the OOD support.
    #[arg(long, default_value_t = 4000)]
    pub support_size: usize,
    /// Behaviour cloning on the samples, or rollouts in the twin.
    #[arg(long, value_enum, default_value_t = Stage1Mode::Bc)]
    pub mode: Stage1Mode,
    /// Hold out every N-th episode (episodes N−1, 2N−1, …) instead of a random `val_fraction`
    /// of samples; enables the closed-loop imitation check. 0 = off.
    #[arg(long, default_value_t = 0)]
    pub holdout_every: usize,
    /// Twin mode: parallel agents.
    #[arg(long, default_value_t = 64)]
    pub num_envs: usize,
    /// Twin mode: control frames to train on (default: epochs × training samples, the BC
    /// budget).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Spawn offset from the expert's pose at its first non-zero action, uniform in ±this
    /// along and across its heading, m.
    #[arg(long, default_value_t = 0.05)]
    pub spawn_offset_m: f64,
    /// Spawn heading offset, uniform in ±this, rad.
    #[arg(long, default_value_t = 0.05)]
    pub spawn_heading_rad: f64,
    /// Twin mode: an agent farther than this from the expert's path starts a new episode
    /// (the loss' a*_t is the expert's nominal action, not a correction, so states beyond
    /// this teach nothing). The thesis has no such reset; 0 = none.
    #[arg(long, default_value_t = 0.5)]
    pub reset_drift_m: f64,
    /// Closed-loop check: DR draws per held-out episode (0 = skip).
    #[arg(long, default_value_t = 8)]
    pub closed_loop_repeats: usize,
    /// Closed-loop check: an episode fails once the agent is farther than this from the
    /// expert's path, m.
    #[arg(long, default_value_t = 0.5)]
    pub drift_limit_m: f64,
    /// Continue the interrupted run in `--out` from its checkpoint ([`CHECKPOINT_FILE`],
    /// written every [`CHECKPOINT_EVERY`] epochs; in the twin, epochs of as many frames as
    /// there are training samples): the networks, the Adam moments, the codewords' use since
    /// their last restart, the training order, the RNG and, in the twin, the agents and their
    /// robots mid-episode. The settings must be the ones the run started with; the
    /// resumed run ends with the uninterrupted run's bytes.
    #[arg(long, default_value_t = false)]
    pub resume: bool,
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
    /// Share of the validation expert actions that the decoder, driven from the prior, does not
    /// reach: none of [`PRIOR_REACH_DRAWS`] draws z ~ N(0, I) (LPC) or none of the codewords
    /// (VQ-LPC) decodes to within the OOD threshold of a*. The converse of `prior_ood_rate`:
    /// an expert primitive Stage II's exploration cannot find (high for the row-change turn
    /// when its latents sit in the prior's tail).
    pub prior_miss_rate: f64,
    /// `prior_miss_rate` over the turning samples only (|ω*| > [`TURNING_OMEGA_RAD_S`]).
    pub prior_miss_rate_turning: f64,
    /// Validation RMSE of ω over the turning samples, rad/s (the posterior, as `val_rmse`).
    pub val_rmse_omega_turning: f64,
    /// Turning samples in the validation set.
    pub val_turning_samples: usize,
    /// LPC: 99th percentile of |μ_j| on validation, per latent dimension (where the posterior
    /// lives).
    pub posterior_mean_abs_p99: Vec<f64>,
    /// LPC: mean posterior σ_j on validation, per latent dimension (≈ 1 where the KL term
    /// collapsed a dimension onto the prior, so the decoder ignores it; the scale Stage II's
    /// initial log-std is chosen against).
    pub posterior_sigma_mean: Vec<f64>,
    /// Mode.
    pub mode: Stage1Mode,
    /// Closed-loop imitation on the held-out episodes (with `--holdout-every`).
    pub closed_loop: Option<twin::ClosedLoop>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The networks being trained: encoder, decoder and (VQ-LPC) codebook.
#[derive(Clone, Serialize, Deserialize)]
pub(crate) struct Model {
    pub(crate) enc: Net,
    pub(crate) dec: Net,
    pub(crate) codebook: Vec<f32>,
}

/// Encoder-input normalisation and action scale, fixed from the dataset before training.
#[derive(Debug, Clone)]
pub(crate) struct Scaling {
    /// Per-input mean and std of the encoder inputs (the expert's samples).
    pub(crate) mean: Vec<f32>,
    pub(crate) std: Vec<f32>,
    /// (s_v, s_ω): raw action = physical / scale.
    pub(crate) action: [f32; 2],
}

impl Scaling {
    /// Normalised encoder input of a physical one.
    pub(crate) fn input(&self, x: &[f32]) -> Vec<f32> {
        x.iter()
            .enumerate()
            .map(|(j, v)| (v - self.mean[j]) / self.std[j])
            .collect()
    }
}

/// The optimiser state and the gradients being accumulated.
#[derive(Clone, Serialize, Deserialize)]
pub(crate) struct Trainer {
    opt_enc: Adam,
    opt_dec: Adam,
    opt_cb: Adam,
    pub(crate) g_enc: Vec<f32>,
    pub(crate) g_dec: Vec<f32>,
    pub(crate) g_cb: Vec<f32>,
    /// Codewords chosen since the last dead-code restart.
    pub(crate) used: Vec<bool>,
    /// Σ reconstruction and Σ latent loss since the last read (divided by `denom` per row).
    pub(crate) sum_recon: f64,
    pub(crate) sum_latent: f64,
}

impl Trainer {
    pub(crate) fn new(m: &Model, args: &Stage1Args) -> Self {
        Self {
            opt_enc: Adam::new(m.enc.params.len(), args.lr),
            opt_dec: Adam::new(m.dec.params.len(), args.lr),
            opt_cb: Adam::new(m.codebook.len(), args.lr),
            g_enc: vec![0.0; m.enc.params.len()],
            g_dec: vec![0.0; m.dec.params.len()],
            g_cb: vec![0.0; m.codebook.len()],
            used: vec![false; args.codebook_size],
            sum_recon: 0.0,
            sum_latent: 0.0,
        }
    }

    /// Loss (1) or (2) on `b` rows: normalised encoder inputs `x` (the proprioceptive part
    /// noised here), raw targets `y`, raw previous actions `ap`. Adds the gradients of
    /// Σ_rows loss / `denom` to the accumulators and returns the raw actions the decoder gave.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn accumulate(
        &mut self,
        m: &Model,
        args: &Stage1Args,
        mut x: Vec<f32>,
        y: &[f32],
        ap: &[f32],
        b: usize,
        denom: f32,
        rng: &mut Pcg64,
    ) -> Vec<f32> {
        let (d, vq) = (args.latent_dim, args.variant == Variant::VqLpc);
        let enc_out = if vq { d } else { 2 * d };
        let dec_in = d + if args.conditioned { 2 } else { 0 };
        // DR on the proprioceptive part (past actions and body velocities).
        for r in 0..b {
            for j in 0..2 * PAST_ACTIONS + 2 {
                let e: f32 = rng.sample(StandardNormal);
                x[r * INPUT_DIM + j] += args.state_noise * e;
            }
        }
        let (mut te, mut td) = (Tape::default(), Tape::default());
        let e_out = m.enc.forward(&x, b, &mut te);
        let bf = denom;
        // Latent z and what the latent loss contributes to dL/d(encoder output).
        let mut z = vec![0.0f32; b * d];
        let mut d_enc = vec![0.0f32; b * enc_out];
        let mut eps_store = vec![0.0f32; b * d];
        for r in 0..b {
            let o = &e_out[r * enc_out..(r + 1) * enc_out];
            if vq {
                let k = nearest(&m.codebook, d, o);
                self.used[k] = true;
                let e = &m.codebook[k * d..(k + 1) * d];
                for j in 0..d {
                    z[r * d + j] = e[j];
                    let diff = o[j] - e[j];
                    self.sum_latent +=
                        f64::from((1.0 + args.beta_c) * diff * diff) / f64::from(denom);
                    // codebook term ‖sg[z_e] − e‖² → e; commitment β_c ‖z_e − sg[e]‖² → z_e.
                    self.g_cb[k * d + j] += -2.0 * diff / bf;
                    d_enc[r * enc_out + j] += 2.0 * args.beta_c * diff / bf;
                }
            } else {
                for j in 0..d {
                    let (mu, lv) = (o[j], o[d + j].clamp(-10.0, 4.0));
                    let eps: f32 = rng.sample(StandardNormal);
                    eps_store[r * d + j] = eps;
                    z[r * d + j] = mu + (0.5 * lv).exp() * eps;
                    self.sum_latent +=
                        f64::from(-0.5 * (1.0 + lv - mu * mu - lv.exp())) / f64::from(denom);
                    d_enc[r * enc_out + j] += args.beta * mu / bf;
                    d_enc[r * enc_out + d + j] += args.beta * 0.5 * (lv.exp() - 1.0) / bf;
                }
            }
        }
        let noisy_ap: Vec<f32>;
        let ap = if args.conditioned && args.prev_action_noise > 0.0 {
            noisy_ap = ap
                .iter()
                .map(|v| {
                    let e: f32 = rng.sample(StandardNormal);
                    v + args.prev_action_noise * e
                })
                .collect();
            &noisy_ap[..]
        } else {
            ap
        };
        let dec_x = decoder_input(&z, ap, b, d, args.conditioned);
        let a = m.dec.forward(&dec_x, b, &mut td);
        let mut da = vec![0.0f32; b * 2];
        for k in 0..b * 2 {
            let diff = a[k] - y[k];
            self.sum_recon += f64::from(diff * diff) / f64::from(denom);
            da[k] = 2.0 * diff / bf;
        }
        let dz_in = m.dec.backward(&td, &da, &mut self.g_dec);
        for r in 0..b {
            for j in 0..d {
                let g = dz_in[r * dec_in + j];
                if vq {
                    d_enc[r * enc_out + j] += g; // straight-through
                } else {
                    let lv = e_out[r * enc_out + d + j].clamp(-10.0, 4.0);
                    d_enc[r * enc_out + j] += g;
                    d_enc[r * enc_out + d + j] += g * eps_store[r * d + j] * 0.5 * (0.5 * lv).exp();
                }
            }
        }
        m.enc.backward(&te, &d_enc, &mut self.g_enc);
        a
    }

    /// One Adam step on the accumulated gradients (each first scaled by `scale`), then clears
    /// them.
    pub(crate) fn step(&mut self, m: &mut Model, args: &Stage1Args, scale: f32) {
        if scale != 1.0 {
            for g in [&mut self.g_enc, &mut self.g_dec, &mut self.g_cb] {
                g.iter_mut().for_each(|v| *v *= scale);
            }
        }
        clip_grad_norm(
            &mut [&mut self.g_enc, &mut self.g_dec, &mut self.g_cb],
            args.max_grad_norm,
        );
        self.opt_enc.step(&mut m.enc.params, &self.g_enc, 1e-8);
        self.opt_dec.step(&mut m.dec.params, &self.g_dec, 1e-8);
        if args.variant == Variant::VqLpc {
            self.opt_cb.step(&mut m.codebook, &self.g_cb, 1e-8);
        }
        for g in [&mut self.g_enc, &mut self.g_dec, &mut self.g_cb] {
            g.iter_mut().for_each(|v| *v = 0.0);
        }
    }

    /// Dead-code restart: codewords nobody chose since the last call are re-seeded at the
    /// encoder outputs of random training samples.
    pub(crate) fn restart_dead_codes(
        &mut self,
        m: &mut Model,
        args: &Stage1Args,
        inputs: &[f32],
        train: &[usize],
        rng: &mut Pcg64,
    ) {
        if args.variant != Variant::VqLpc {
            return;
        }
        let d = args.latent_dim;
        for (k, u) in self.used.iter().enumerate() {
            if !u {
                let r = train[rng.random_range(0..train.len())];
                let o = m
                    .enc
                    .predict(&inputs[r * INPUT_DIM..(r + 1) * INPUT_DIM], 1);
                m.codebook[k * d..(k + 1) * d].copy_from_slice(&o);
            }
        }
        self.used.iter_mut().for_each(|u| *u = false);
    }
}

/// Epochs between two checkpoints (in the twin, epochs of `train.len()` frames).
pub const CHECKPOINT_EVERY: usize = 10;

/// The file in `--out` that `--resume` continues from (`checkpoint.json` is the trained
/// model).
pub const CHECKPOINT_FILE: &str = "stage1_checkpoint.json";

/// What `--resume` continues from: everything a later epoch reads, so that the resumed run
/// is the uninterrupted one bit for bit.
#[derive(Serialize, Deserialize)]
pub(crate) struct Stage1Checkpoint {
    /// The run's settings (`Stage1Args` but `--resume` and `--out`), to refuse resuming
    /// another run.
    pub(crate) settings: String,
    /// [`fingerprint`] of the samples, to refuse bags whose content changed under their names.
    pub(crate) data: u64,
    /// The first epoch still to run.
    pub(crate) next_epoch: usize,
    /// Encoder, decoder, codebook.
    pub(crate) model: Model,
    /// Adam moments, gradients accumulated towards the next step, codewords used.
    pub(crate) trainer: Trainer,
    /// Training rows in their current order (each epoch shuffles the last one's order).
    pub(crate) train: Vec<usize>,
    /// The run's RNG as the next epoch finds it.
    pub(crate) rng: Pcg64,
    /// Twin mode: the agents, their robots and the running counters.
    pub(crate) twin: Option<twin::TwinCheckpoint>,
}

/// `args` as a checkpoint records them: all but `--resume` and `--out` (a run's folder may be
/// moved before it resumes).
fn checkpoint_settings(args: &Stage1Args) -> String {
    format!(
        "{:?}",
        Stage1Args {
            resume: false,
            out: PathBuf::new(),
            ..args.clone()
        }
    )
}

/// FNV-1a over the samples' bits: equal for the same demonstrations.
fn fingerprint(ds: &dataset::Dataset) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let words = ds.inputs.iter().chain(&ds.actions).chain(&ds.prev_actions);
    for w in words.map(|v| v.to_bits()).chain([ds.len() as u32]) {
        for b in w.to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Where and when a run checkpoints.
pub(crate) struct Checkpoints {
    path: PathBuf,
    pub(crate) settings: String,
    pub(crate) data: u64,
    stop_after: Option<usize>,
}

impl Checkpoints {
    /// Writes `c`; true when the run is to stop there, as an interrupted run would.
    pub(crate) fn save(&self, c: &Stage1Checkpoint) -> anyhow::Result<bool> {
        crate::resume::write_atomic(&self.path, &serde_json::to_string(c)?)?;
        Ok(self.stop_after == Some(c.next_epoch))
    }
}

/// Runs Stage I.
pub fn run(args: &Stage1Args) -> anyhow::Result<Stage1Report> {
    run_until(args, None)?.context("the run stopped before its end")
}

/// Runs Stage I, or, with `stop_after: Some(n)`, stops once epoch `n` has run and been
/// checkpointed, as an interrupted run would (no export, `None`): what a resume test needs.
/// `n` must be a multiple of [`CHECKPOINT_EVERY`].
pub fn run_until(
    args: &Stage1Args,
    stop_after: Option<usize>,
) -> anyhow::Result<Option<Stage1Report>> {
    let t0 = std::time::Instant::now();
    println!("stage1 args: {args:?}");
    std::fs::create_dir_all(&args.out)?;
    let ds = dataset::load(&args.bags)?;
    run_on_until(args, &ds, t0, stop_after)
}

/// Runs Stage I on a loaded dataset (`t0`: the run's start, for the wall time).
pub fn run_on(
    args: &Stage1Args,
    ds: &dataset::Dataset,
    t0: std::time::Instant,
) -> anyhow::Result<Stage1Report> {
    run_on_until(args, ds, t0, None)?.context("the run stopped before its end")
}

/// What Stage I scales by: the action scale (the experts' largest |v| and |ω|, rounded up to
/// 0.1) and the inputs' normalisation (training only: this encoder is discarded after Stage I).
fn scaling_of(ds: &dataset::Dataset) -> Scaling {
    let n = ds.len();
    let mut scale = [0.1f32; 2];
    for a in ds.actions.chunks_exact(2) {
        for k in 0..2 {
            scale[k] = scale[k].max((a[k].abs() * 10.0).ceil() / 10.0);
        }
    }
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
    Scaling {
        std: std.iter().map(|v| (v.sqrt() as f32).max(1e-3)).collect(),
        mean: mean.iter().map(|v| *v as f32).collect(),
        action: scale,
    }
}

/// The untrained encoder and decoder (and, for VQ-LPC, the codebook seeded at the encoder's
/// outputs for random training samples).
fn new_model(args: &Stage1Args, inputs: &[f32], train: &[usize], rng: &mut Pcg64) -> Model {
    let (d, h) = (args.latent_dim, args.hidden);
    let vq = args.variant == Variant::VqLpc;
    let enc_out = if vq { d } else { 2 * d };
    let dec_in = d + if args.conditioned { 2 } else { 0 };
    let mut m = Model {
        enc: Net::new(&[INPUT_DIM, h, h, enc_out], Act::Tanh, 1.0, rng).on(args.backend),
        dec: Net::new(&[dec_in, h, h, 2], Act::Tanh, 1.0, rng).on(args.backend),
        codebook: Vec::new(),
    };
    if vq {
        // Seed the codebook at encoder outputs of random samples.
        let rows: Vec<usize> = (0..args.codebook_size)
            .map(|_| train[rng.random_range(0..train.len())])
            .collect();
        let x = gather(inputs, INPUT_DIM, &rows);
        m.codebook = m.enc.predict(&x, rows.len());
    }
    m
}

/// Behaviour cloning: epochs `first_epoch..args.epochs` over the training split (its order
/// reshuffled each epoch), a metrics line per epoch, a checkpoint every [`CHECKPOINT_EVERY`];
/// returns the last epoch's validation (`last_val` when no epoch is left), or `None` when `ck`
/// stopped the run at a checkpoint.
#[allow(clippy::too_many_arguments)]
fn train_bc(
    m: &mut Model,
    tr: &mut Trainer,
    args: &Stage1Args,
    data: &twin::TrainData<'_>,
    metrics: &mut std::fs::File,
    rng: &mut Pcg64,
    ck: &Checkpoints,
    scale: [f32; 2],
    first_epoch: usize,
    mut last_val: (f64, [f64; 2], usize),
) -> anyhow::Result<Option<(f64, [f64; 2], usize)>> {
    let mut train = data.train.to_vec();
    let steps_per_epoch = train.len().div_ceil(args.batch_size);
    let pb = ProgressBar::new((args.epochs * steps_per_epoch) as u64);
    pb.set_style(ProgressStyle::with_template(
        "stage1 {bar:40} {pos}/{len} {msg} [{elapsed}<{eta}]",
    )?);
    pb.set_position((first_epoch.min(args.epochs) * steps_per_epoch) as u64);
    for epoch in first_epoch..args.epochs {
        shuffle(&mut train, rng);
        (tr.sum_recon, tr.sum_latent) = (0.0, 0.0);
        for rows in train.chunks(args.batch_size) {
            let b = rows.len();
            let x = gather(data.inputs, INPUT_DIM, rows);
            let y = gather(data.targets, 2, rows);
            let ap = gather(data.prevs, 2, rows);
            tr.accumulate(m, args, x, &y, &ap, b, b as f32, rng);
            tr.step(m, args, 1.0);
            pb.inc(1);
        }
        tr.restart_dead_codes(m, args, data.inputs, &train, rng);
        last_val = data.validate(m, args, scale);
        let line = serde_json::json!({
            "epoch": epoch,
            "losses/recon": tr.sum_recon / steps_per_epoch as f64,
            "losses/latent": tr.sum_latent / steps_per_epoch as f64,
            "losses/val_recon": last_val.0,
            "charts/val_rmse_v": last_val.1[0],
            "charts/val_rmse_omega": last_val.1[1],
            "charts/codes_used": last_val.2,
        });
        use std::io::Write;
        writeln!(metrics, "{line}")?;
        pb.set_message(format!(
            "recon {:.4} val {:.4}",
            tr.sum_recon / steps_per_epoch as f64,
            last_val.0
        ));
        if (epoch + 1) % CHECKPOINT_EVERY == 0 {
            let c = Stage1Checkpoint {
                settings: ck.settings.clone(),
                data: ck.data,
                next_epoch: epoch + 1,
                model: m.clone(),
                trainer: tr.clone(),
                train: train.clone(),
                rng: rng.clone(),
                twin: None,
            };
            if ck.save(&c)? {
                pb.abandon();
                return Ok(None);
            }
        }
    }
    pb.finish();
    Ok(Some(last_val))
}

/// Whether expert episode `e` is held out (`--holdout-every`: every k-th episode).
fn is_held_out(args: &Stage1Args, e: usize) -> bool {
    args.holdout_every > 0 && e % args.holdout_every == args.holdout_every - 1
}

/// The validation and training sample rows, in a seeded shuffled order: the samples of the
/// held-out episodes against the rest, or the first `--val-fraction` against the rest.
fn split_samples(
    args: &Stage1Args,
    ds: &dataset::Dataset,
    rng: &mut Pcg64,
) -> (Vec<usize>, Vec<usize>) {
    let n = ds.len();
    let mut order: Vec<usize> = (0..n).collect();
    shuffle(&mut order, rng);
    if args.holdout_every > 0 {
        order
            .iter()
            .partition(|&&i| is_held_out(args, ds.sample_episode[i]))
    } else {
        let n_val = ((n as f64) * args.val_fraction) as usize;
        let (val, train) = order.split_at(n_val);
        (val.to_vec(), train.to_vec())
    }
}

/// The frozen decoder as Stage II's action space, with its out-of-support check: a seeded
/// subsample of the expert actions.
fn controller_of(
    m: &Model,
    args: &Stage1Args,
    ds: &dataset::Dataset,
    scale: [f32; 2],
    rng: &mut Pcg64,
) -> Controller {
    let mut idx: Vec<usize> = (0..ds.len()).collect();
    shuffle(&mut idx, rng);
    let support: Vec<[f32; 2]> = idx
        .iter()
        .take(args.support_size)
        .map(|&i| [ds.actions[2 * i], ds.actions[2 * i + 1]])
        .collect();
    Controller {
        variant: args.variant,
        conditioned: args.conditioned,
        latent_dim: args.latent_dim,
        codebook: m.codebook.clone(),
        decoder: m.dec.clone(),
        action_scale: scale,
        ood_threshold: ood_threshold(&support, scale),
        expert_actions: support,
    }
}

/// `controller.json`, the networks with their input normalisation (`checkpoint.json`) and
/// the decoder in the model contract (`decoder.onnx`), in `args.out`.
fn write_outputs(
    m: &Model,
    controller: &Controller,
    scaling: &Scaling,
    args: &Stage1Args,
) -> anyhow::Result<()> {
    controller.save(&args.out.join("controller.json"))?;
    std::fs::write(
        args.out.join("checkpoint.json"),
        serde_json::to_string(
            &serde_json::json!({"encoder": m.enc, "decoder": m.dec, "codebook": m.codebook, "input_mean": scaling.mean, "input_std": scaling.std}),
        )?,
    )?;
    crate::export::write_decoder(controller, &args.out.join("decoder.onnx"))?;
    Ok(())
}

impl Stage1Report {
    /// The report of a run on `ds` that validated at `last_val` (reconstruction MSE, RMSE of
    /// v and ω, codes used) with `coverage`, started at `t0`.
    fn of(
        ds: &dataset::Dataset,
        last_val: (f64, [f64; 2], usize),
        coverage: LatentCoverage,
        mode: Stage1Mode,
        closed_loop: Option<twin::ClosedLoop>,
        t0: std::time::Instant,
    ) -> Self {
        Self {
            samples: ds.len(),
            episodes: ds.episodes,
            val_recon: last_val.0,
            val_rmse: last_val.1,
            codes_used: last_val.2,
            posterior_ood_rate: coverage.posterior_ood_rate,
            prior_ood_rate: coverage.prior_ood_rate,
            prior_miss_rate: coverage.prior_miss_rate,
            prior_miss_rate_turning: coverage.prior_miss_rate_turning,
            val_rmse_omega_turning: coverage.val_rmse_omega_turning,
            val_turning_samples: coverage.val_turning_samples,
            posterior_mean_abs_p99: coverage.posterior_mean_abs_p99,
            posterior_sigma_mean: coverage.posterior_sigma_mean,
            mode,
            closed_loop,
            wall_s: t0.elapsed().as_secs_f64(),
        }
    }
}

/// [`run_on`], stopping as [`run_until`] does.
pub fn run_on_until(
    args: &Stage1Args,
    ds: &dataset::Dataset,
    t0: std::time::Instant,
    stop_after: Option<usize>,
) -> anyhow::Result<Option<Stage1Report>> {
    args.backend.available()?;
    std::fs::create_dir_all(&args.out)?;
    anyhow::ensure!(ds.len() > 10, "only {} samples in the bags", ds.len());
    let n = ds.len();
    let scaling = scaling_of(ds);
    let scale = scaling.action;
    let inputs: Vec<f32> = ds
        .inputs
        .chunks_exact(INPUT_DIM)
        .flat_map(|x| scaling.input(x))
        .collect();
    let raw = |v: &[f32]| -> Vec<f32> {
        v.chunks_exact(2)
            .flat_map(|a| [a[0] / scale[0], a[1] / scale[1]])
            .collect()
    };
    let targets = raw(&ds.actions);
    let prevs = raw(&ds.prev_actions);

    let mut rng = Pcg64::seed_from_u64(args.seed);
    let held_out = |e: usize| is_held_out(args, e);
    let (val, mut train) = split_samples(args, ds, &mut rng);
    anyhow::ensure!(
        !train.is_empty(),
        "no training samples left after the hold-out"
    );

    let mut m = new_model(args, &inputs, &train, &mut rng);
    let mut tr = Trainer::new(&m, args);
    let ck = Checkpoints {
        path: args.out.join(CHECKPOINT_FILE),
        settings: checkpoint_settings(args),
        data: fingerprint(ds),
        stop_after,
    };
    // Resuming replaces what the steps above built with what the checkpoint holds; they ran
    // anyway, for the split and the shapes to check it against.
    let mut twin_resume = None;
    let mut first_epoch = 0;
    if args.resume {
        let c = read_checkpoint(&ck, args.mode, &m, &tr, &train)?;
        first_epoch = c.next_epoch;
        (m, tr, train, rng, twin_resume) = (c.model, c.trainer, c.train, c.rng, c.twin);
        // The backend is the run's setting, not saved with the networks.
        m.enc.backend = args.backend;
        m.dec.backend = args.backend;
        if args.mode == Stage1Mode::Bc {
            println!("stage1: resuming at epoch {first_epoch} of {}", args.epochs);
        }
    }
    println!(
        "stage1 ({:?}): {n} samples from {} episodes, action scale {scale:?}, {} train / {} val",
        args.mode,
        ds.episodes,
        train.len(),
        val.len()
    );
    let mut metrics =
        crate::resume::open_metrics(&args.out.join("metrics.jsonl"), "epoch", first_epoch)?;
    // What the last epoch's validation gave: a pure function of the model, so a resumed run
    // recomputes it rather than checkpointing it.
    let mut last_val = if first_epoch > 0 {
        validate(&m, args, &inputs, &targets, &prevs, &val, scale)
    } else {
        (0.0, [0.0; 2], 0)
    };
    let data = twin::TrainData {
        inputs: &inputs,
        targets: &targets,
        prevs: &prevs,
        train: &train,
        val: &val,
    };
    match args.mode {
        Stage1Mode::Bc => {
            let bc = train_bc(
                &mut m,
                &mut tr,
                args,
                &data,
                &mut metrics,
                &mut rng,
                &ck,
                scale,
                first_epoch,
                last_val,
            )?;
            let Some(v) = bc else {
                return Ok(None);
            };
            last_val = v;
        }
        Stage1Mode::Twin => {
            let episodes: Vec<usize> = (0..ds.expert_episodes.len())
                .filter(|e| !held_out(*e))
                .collect();
            let trained = twin::train(
                &mut m,
                &mut tr,
                args,
                &ds.expert_episodes,
                &episodes,
                &scaling,
                &data,
                &mut metrics,
                &mut rng,
                &ck,
                twin_resume,
            )?;
            let Some(v) = trained else {
                return Ok(None);
            };
            last_val = v;
        }
    }

    let closed_loop = if args.holdout_every > 0 && args.closed_loop_repeats > 0 {
        let episodes: Vec<usize> = (0..ds.expert_episodes.len())
            .filter(|e| held_out(*e))
            .collect();
        let r = twin::closed_loop(&m, args, &ds.expert_episodes, &episodes, &scaling)?;
        println!("stage1 closed loop: {}", serde_json::to_string(&r)?);
        Some(r)
    } else {
        None
    };

    let controller = controller_of(&m, args, ds, scale, &mut rng);
    let coverage = latent_coverage(&m, &controller, args, &inputs, &targets, &prevs, &val);
    write_outputs(&m, &controller, &scaling, args)?;
    let report = Stage1Report::of(ds, last_val, coverage, args.mode, closed_loop, t0);
    std::fs::write(
        args.out.join("stage1_report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    println!("stage1 done: {}", serde_json::to_string(&report)?);
    Ok(Some(report))
}

/// The checkpoint `--resume` continues from, refused when it is another run's, was written
/// on other demonstrations, or does not fit the networks and split this run builds (`m`, `tr`,
/// `train`).
fn read_checkpoint(
    ck: &Checkpoints,
    mode: Stage1Mode,
    m: &Model,
    tr: &Trainer,
    train: &[usize],
) -> anyhow::Result<Stage1Checkpoint> {
    let c: Stage1Checkpoint = crate::resume::read_checkpoint(
        &ck.path,
        "Stage I",
        &ck.settings,
        |c: &Stage1Checkpoint| &c.settings,
    )?;
    let path = ck.path.display();
    anyhow::ensure!(
        c.data == ck.data,
        "--resume: {path} was written on other demonstrations (the bags' samples changed)"
    );
    let shape = |m: &Model, tr: &Trainer| {
        [
            m.enc.params.len(),
            m.dec.params.len(),
            m.codebook.len(),
            tr.opt_enc.size(),
            tr.opt_dec.size(),
            tr.opt_cb.size(),
            tr.g_enc.len(),
            tr.g_dec.len(),
            tr.g_cb.len(),
            tr.used.len(),
        ]
    };
    let (mut ours, mut theirs) = (train.to_vec(), c.train.clone());
    ours.sort_unstable();
    theirs.sort_unstable();
    anyhow::ensure!(
        shape(&c.model, &c.trainer) == shape(m, tr)
            && c.model.enc.sizes == m.enc.sizes
            && c.model.dec.sizes == m.dec.sizes
            && ours == theirs
            && c.twin.is_some() == (mode == Stage1Mode::Twin),
        "--resume: {path} does not fit this run's networks or training split"
    );
    Ok(c)
}

pub(crate) fn validate(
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

/// Prior draws per validation sample in [`Stage1Report::prior_miss_rate`] (LPC).
pub const PRIOR_REACH_DRAWS: usize = 256;
/// |ω| above which an expert sample counts as turning, rad/s (the row-change half circle
/// commands ≈ 0.7–1.4; the NMPC's routes mostly stay below).
pub const TURNING_OMEGA_RAD_S: f32 = 0.6;

/// How the latent space covers the expert actions on the validation rows, see
/// [`Stage1Report`].
#[derive(Debug, Clone, Default)]
struct LatentCoverage {
    posterior_ood_rate: f64,
    prior_ood_rate: f64,
    prior_miss_rate: f64,
    prior_miss_rate_turning: f64,
    val_rmse_omega_turning: f64,
    val_turning_samples: usize,
    posterior_mean_abs_p99: Vec<f64>,
    posterior_sigma_mean: Vec<f64>,
}

/// [`LatentCoverage`] on the validation rows. Its own RNG stream, so it changes nothing of
/// the training.
fn latent_coverage(
    m: &Model,
    c: &Controller,
    args: &Stage1Args,
    inputs: &[f32],
    targets: &[f32],
    prevs: &[f32],
    val: &[usize],
) -> LatentCoverage {
    const PRIOR_DRAWS: usize = 4;
    let (d, b) = (args.latent_dim, val.len());
    if b == 0 {
        return LatentCoverage::default();
    }
    let vq = args.variant == Variant::VqLpc;
    let o = m.enc.predict(&gather(inputs, INPUT_DIM, val), b);
    let eo = o.len() / b;
    let mut rng = Pcg64::seed_from_u64(args.seed ^ 0x00c0_ffee);
    // A second stream for the reach draws, so `prior_ood_rate` stays what it was.
    let mut reach_rng = Pcg64::seed_from_u64(args.seed ^ 0x0000_beef);
    let ood = |raw: [f32; 2]| c.is_ood([raw[0] * c.action_scale[0], raw[1] * c.action_scale[1]]);
    let (mut n_post, mut n_prior) = (0usize, 0usize);
    let (mut n_miss, mut n_miss_turn, mut n_turn, mut se_turn) = (0usize, 0usize, 0usize, 0.0f64);
    let mut abs_mu = vec![Vec::with_capacity(b); if vq { 0 } else { d }];
    let mut sigma = vec![0.0f64; if vq { 0 } else { d }];
    // Distance of two raw actions in the OOD metric's scaled axes (raw = physical / scale,
    // which is the metric's scaling).
    let dist = |p: [f32; 2], q: [f32; 2]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
    for (q, &r) in val.iter().enumerate() {
        let a_prev = [prevs[2 * r], prevs[2 * r + 1]];
        let target = [targets[2 * r], targets[2 * r + 1]];
        let turning = (target[1] * c.action_scale[1]).abs() > TURNING_OMEGA_RAD_S;
        let or = &o[q * eo..(q + 1) * eo];
        let post = if vq {
            c.decode_code(nearest(&m.codebook, d, or), a_prev)
        } else {
            c.decode(&or[..d], a_prev)
        };
        n_post += usize::from(ood(post));
        let reached = if vq {
            (0..c.codebook_size())
                .any(|k| dist(c.decode_code(k, a_prev), target) <= c.ood_threshold)
        } else {
            (0..PRIOR_REACH_DRAWS).any(|_| {
                let z: Vec<f32> = (0..d).map(|_| reach_rng.sample(StandardNormal)).collect();
                dist(c.decode(&z, a_prev), target) <= c.ood_threshold
            })
        };
        n_miss += usize::from(!reached);
        if turning {
            n_turn += 1;
            n_miss_turn += usize::from(!reached);
            se_turn += f64::from((post[1] - target[1]) * c.action_scale[1]).powi(2);
        }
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
    LatentCoverage {
        posterior_ood_rate: n_post as f64 / b as f64,
        prior_ood_rate: n_prior as f64 / (PRIOR_DRAWS * b) as f64,
        prior_miss_rate: n_miss as f64 / b as f64,
        prior_miss_rate_turning: n_miss_turn as f64 / n_turn.max(1) as f64,
        val_rmse_omega_turning: (se_turn / n_turn.max(1) as f64).sqrt(),
        val_turning_samples: n_turn,
        posterior_mean_abs_p99: p99,
        posterior_sigma_mean: sigma,
    }
}

pub(crate) fn decoder_input(
    z: &[f32],
    a_prev: &[f32],
    b: usize,
    d: usize,
    conditioned: bool,
) -> Vec<f32> {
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

pub(crate) fn gather(data: &[f32], width: usize, rows: &[usize]) -> Vec<f32> {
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
