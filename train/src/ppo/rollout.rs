//! One iteration's rollout: every environment stepped `num_steps` times with actions drawn
//! from the actor's head (a Gaussian over the latent or the raw command, or a categorical over
//! the codewords) and decoded by the frozen Stage I decoder, the critic's values beside them;
//! then GAE(γ, λ) over the stored rewards.
use rand::RngExt;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use super::batch::Frozen;
use super::update::{both, NetThreads};
use super::{softmax, Space};
use crate::controller::Controller;
use crate::perception::stage2_encoder::Stage2Backbone;
use crate::tasks::{RewardTerm, VecEnv};

/// What the networks read of the environments: the observation (with a backbone, what its
/// frozen part makes of it) and, for an asymmetric critic, the privileged extras after it.
pub struct Inputs<'a> {
    pub backbone: Option<&'a Stage2Backbone>,
    /// Environments stepped side by side.
    pub n_env: usize,
    /// Width of an observation row the networks see.
    pub obs_dim: usize,
    /// Privileged extras of a critic row (0: the critic sees the observation alone).
    pub ext_dim: usize,
}

impl Inputs<'_> {
    /// The networks' observation rows of the environments' raw observations `raw`.
    pub fn observe(&self, raw: &[f32]) -> Vec<f32> {
        match self.backbone {
            Some(b) => b.features(raw, self.n_env),
            None => raw.to_vec(),
        }
    }

    /// The critic's rows: each of the `n` observation rows of `x`, then its extras in `ext`.
    pub fn critic_rows(&self, x: &[f32], ext: &[f32], n: usize) -> Vec<f32> {
        let (obs_dim, ext_dim) = (self.obs_dim, self.ext_dim);
        if ext_dim == 0 {
            return x.to_vec();
        }
        (0..n)
            .flat_map(|r| {
                x[r * obs_dim..(r + 1) * obs_dim]
                    .iter()
                    .chain(&ext[r * ext_dim..(r + 1) * ext_dim])
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The critic's extras of the environments now (none without them).
    pub fn extras(&self, envs: &VecEnv) -> Vec<f32> {
        if self.ext_dim > 0 {
            envs.critic_extras()
        } else {
            Vec::new()
        }
    }
}

/// How an action is drawn from the actor's head and made a command.
pub struct Sampler<'a> {
    pub space: &'a Space<'a>,
    pub controller: Option<&'a Controller>,
    /// Action scale (s_v, s_ω): the decoder's or the direct baseline's.
    pub scale: [f32; 2],
    /// Reward of a step whose command lies outside the decoder's support (0: not judged).
    pub ood_weight: f32,
}

/// One environment's draw.
struct Draw {
    logp: f32,
    /// The command, physical units.
    command: [f32; 2],
    out_of_support: bool,
}

impl Sampler<'_> {
    /// Draws an action from the head `hd` (log-std `log_std` for a Gaussian), stores it in
    /// `act` (the Gaussian sample, or `[code index]`) and decodes it, the environment's last
    /// command `last` (physical units) conditioning the decoder.
    fn draw(
        &self,
        hd: &[f32],
        log_std: &[f32],
        last: [f32; 2],
        act: &mut [f32],
        rng: &mut Pcg64,
    ) -> Draw {
        let scale = self.scale;
        let a_prev_raw = [last[0] / scale[0], last[1] / scale[1]];
        let (logp, raw) = match self.space {
            Space::Gaussian { dim, controller } => {
                let mut z = vec![0.0f32; *dim];
                let mut lp = 0.0f32;
                for j in 0..*dim {
                    let e: f32 = rng.sample(StandardNormal);
                    let s = log_std[j].exp();
                    z[j] = hd[j] + s * e;
                    lp += -0.5 * e * e - log_std[j] - 0.918_938_5;
                }
                act[..*dim].copy_from_slice(&z);
                let raw = match controller {
                    Some(c) => c.decode(&z, a_prev_raw),
                    None => [z[0].clamp(-1.0, 1.0), z[1].clamp(-1.0, 1.0)],
                };
                (lp, raw)
            }
            Space::Categorical { controller } => {
                let p = softmax(hd);
                let u: f32 = rng.random_range(0.0..1.0);
                let mut k = 0;
                let mut acc = p[0];
                while acc < u && k + 1 < p.len() {
                    k += 1;
                    acc += p[k];
                }
                act[0] = k as f32;
                (p[k].max(1e-30).ln(), controller.decode_code(k, a_prev_raw))
            }
        };
        let command = [raw[0] * scale[0], raw[1] * scale[1]];
        let out_of_support =
            self.ood_weight != 0.0 && self.controller.is_some_and(|c| c.is_ood(command));
        Draw {
            logp,
            command,
            out_of_support,
        }
    }
}

/// One iteration's rollout, row `step * n_env + env`.
pub struct Buffers {
    /// Observation rows the networks saw.
    pub obs: Vec<f32>,
    /// Sampled actions: the Gaussian sample, or `[code index]`.
    pub act: Vec<f32>,
    pub logp: Vec<f32>,
    pub rew: Vec<f32>,
    /// 1 where the row's observation starts a new episode.
    pub done: Vec<f32>,
    pub val: Vec<f32>,
    /// The critic's privileged extras.
    pub ext: Vec<f32>,
    /// Whether each environment's last step ended its episode.
    pub next_done: Vec<f32>,
}

impl Buffers {
    /// Zeroed storage of `batch` rows over `n_env` environments.
    pub fn new(batch: usize, n_env: usize, inputs: &Inputs<'_>, out_dim: usize) -> Self {
        Self {
            obs: vec![0.0; batch * inputs.obs_dim],
            act: vec![0.0; batch * out_dim.max(1)],
            logp: vec![0.0; batch],
            rew: vec![0.0; batch],
            done: vec![0.0; batch],
            val: vec![0.0; batch],
            ext: vec![0.0; batch * inputs.ext_dim],
            next_done: vec![0.0; n_env],
        }
    }
}

/// What an iteration's steps and finished episodes add up to.
#[derive(Debug, Default)]
pub struct Counts {
    pub episodes: usize,
    pub successes: usize,
    pub collisions: usize,
    pub timeouts: usize,
    /// Steps whose command lay outside the decoder's support (when judged).
    pub out_of_support: usize,
    /// Σ of the rewards.
    pub return_sum: f64,
    /// Σ of each reward term, in [`RewardTerm::ALL`]'s order.
    pub term_sums: [f64; RewardTerm::ALL.len()],
    /// Seconds spent stepping the environments.
    pub env_step_s: f64,
}

/// The actor's and the critic's passes of a rollout, and the log-std of a Gaussian head.
pub struct Policy<'a> {
    pub actor: &'a Frozen<'a>,
    pub critic: &'a Frozen<'a>,
    pub log_std: &'a [f32],
    pub threads: NetThreads,
}

/// Steps every environment `steps` times from its current state, storing each row in `buf`.
pub fn collect(
    policy: &Policy<'_>,
    sampler: &Sampler<'_>,
    inputs: &Inputs<'_>,
    envs: &mut VecEnv,
    buf: &mut Buffers,
    steps: usize,
    rng: &mut Pcg64,
) -> Counts {
    let (n_env, obs_dim, ext_dim) = (inputs.n_env, inputs.obs_dim, inputs.ext_dim);
    let out_dim = buf.act.len() / buf.logp.len().max(1);
    let mut counts = Counts::default();
    for step in 0..steps {
        let row0 = step * n_env;
        let rows = row0..row0 + n_env;
        // Raw observation of every env.
        buf.obs[row0 * obs_dim..(row0 + n_env) * obs_dim]
            .copy_from_slice(&inputs.observe(&envs.obs));
        buf.done[rows.clone()].copy_from_slice(&buf.next_done);
        let raw = &buf.obs[row0 * obs_dim..(row0 + n_env) * obs_dim];
        let ext = &mut buf.ext[row0 * ext_dim..(row0 + n_env) * ext_dim];
        if ext_dim > 0 {
            ext.copy_from_slice(&envs.critic_extras());
        }
        let critic_rows = inputs.critic_rows(raw, ext, n_env);
        let (head, values) = both(
            policy.threads,
            || policy.actor.predict(raw),
            || policy.critic.predict(&critic_rows),
        );
        let mut commands = vec![[0.0f32; 2]; n_env];
        let mut out_of_support = vec![false; n_env];
        for i in 0..n_env {
            let row = row0 + i;
            buf.val[row] = values[i];
            let draw = sampler.draw(
                &head[i * out_dim..(i + 1) * out_dim],
                policy.log_std,
                envs.envs[i].last_action(),
                &mut buf.act[row * out_dim..(row + 1) * out_dim],
                rng,
            );
            buf.logp[row] = draw.logp;
            commands[i] = draw.command;
            out_of_support[i] = draw.out_of_support;
        }
        let env_start = std::time::Instant::now();
        let outs = envs.step(&commands);
        counts.env_step_s += env_start.elapsed().as_secs_f64();
        for i in 0..n_env {
            for (sum, term) in counts.term_sums.iter_mut().zip(RewardTerm::ALL) {
                *sum += f64::from(outs[i].rewards.of(term));
            }
            let ood_penalty = if out_of_support[i] {
                sampler.ood_weight
            } else {
                0.0
            };
            counts.term_sums[RewardTerm::OutOfSupport as usize] += f64::from(ood_penalty);
            counts.out_of_support += usize::from(out_of_support[i]);
            buf.rew[row0 + i] = outs[i].reward + ood_penalty;
            buf.next_done[i] = if outs[i].done { 1.0 } else { 0.0 };
            counts.return_sum += f64::from(buf.rew[row0 + i]);
            if outs[i].done {
                counts.episodes += 1;
                counts.successes += usize::from(outs[i].success);
                counts.collisions += usize::from(outs[i].collided);
                counts.timeouts += usize::from(outs[i].timed_out);
            }
        }
    }
    counts
}

/// GAE(γ, λ) advantages of the rollout in `buf` (`n_env` environments), bootstrapped from
/// the critic's `next_value` of the states after it; and the returns, advantage + value.
pub fn gae(
    buf: &Buffers,
    next_value: &[f32],
    n_env: usize,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let batch = buf.rew.len();
    let n_steps = batch / n_env.max(1);
    let mut adv = vec![0.0f32; batch];
    let mut lastgae = vec![0.0f32; n_env];
    for t in (0..n_steps).rev() {
        for i in 0..n_env {
            let (nonterminal, nextv) = if t == n_steps - 1 {
                (1.0 - buf.next_done[i], next_value[i])
            } else {
                (
                    1.0 - buf.done[(t + 1) * n_env + i],
                    buf.val[(t + 1) * n_env + i],
                )
            };
            let k = t * n_env + i;
            let delta = buf.rew[k] + gamma * nextv * nonterminal - buf.val[k];
            lastgae[i] = delta + gamma * lambda * nonterminal * lastgae[i];
            adv[k] = lastgae[i];
        }
    }
    let returns: Vec<f32> = adv.iter().zip(&buf.val).map(|(a, v)| a + v).collect();
    (adv, returns)
}
