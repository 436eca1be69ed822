//! The PPO update over one rollout: epochs of shuffled minibatches, each the clipped surrogate
//! with its entropy bonus on the actor (and the Gaussian head's log-std), the clipped value loss
//! on the critic, one global gradient clip, Adam.
//!
//! Within a minibatch the actor's and the critic's passes share nothing until the gradient
//! clip, so with two threads they run side by side ([`NetThreads`]). Each pass does the same
//! arithmetic in the same order on either thread, so a run's bytes do not depend on the thread
//! count; on 2 cores the update, most of a grid task's Stage II time, takes about half as long.
use rand_pcg::Pcg64;

use super::batch::{Batch, InputNorm};
use super::{softmax, Agent, Space, Stage2Args};
use crate::nn::{clip_grad_norm, Adam, Tape};

/// How many threads compute the actor's and the critic's passes: 1 runs them one after the
/// other, 2 (or more: there are two networks) side by side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetThreads(pub usize);

impl NetThreads {
    /// Two where the machine has two cores, else one.
    pub fn available() -> Self {
        Self(std::thread::available_parallelism().map_or(1, |n| n.get().min(2)))
    }

    fn side_by_side(self) -> bool {
        self.0 >= 2
    }
}

/// Runs `a` and `b`, on two threads when `threads` allows; their results in order.
pub fn both<A: Send, B: Send>(
    threads: NetThreads,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if !threads.side_by_side() {
        let ra = a();
        return (ra, b());
    }
    std::thread::scope(|s| {
        let hb = s.spawn(b);
        let ra = a();
        (ra, hb.join().expect("a network pass panicked"))
    })
}

/// What the update reads of the rollout, one entry per row of the batch.
pub struct Rollout<'a> {
    /// The actor's input rows.
    pub actor_batch: &'a Batch,
    /// The critic's input rows (the observation, then the privileged extras).
    pub critic_batch: &'a Batch,
    /// The actor's and the critic's input normalisation, frozen for the iteration.
    pub actor_norm: &'a InputNorm,
    pub critic_norm: &'a InputNorm,
    /// Sampled actions, `out_dim` per row: the Gaussian sample, or `[code index]`.
    pub actions: &'a [f32],
    /// Log-probability of each action under the rollout's policy.
    pub logp: &'a [f32],
    /// GAE advantages.
    pub advantages: &'a [f32],
    /// The rollout critic's values.
    pub values: &'a [f32],
    /// Advantage + value: the value loss' targets.
    pub returns: &'a [f32],
}

/// Adam of the actor, the critic and the log-std.
pub struct Optimisers<'a> {
    pub actor: &'a mut Adam,
    pub critic: &'a mut Adam,
    pub log_std: &'a mut Adam,
}

/// Each minibatch's mean losses, summed over the minibatches run.
#[derive(Debug, Default, Clone, Copy)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
    /// Minibatches run (fewer than epochs × minibatches when `--target-kl` stopped them).
    pub minibatches: usize,
}

/// The update's settings, from the run's arguments.
struct Coefs {
    clip: f32,
    ent: f32,
    vf: f32,
}

/// Runs the update's epochs over `rollout` in minibatches of `mb` rows, shuffled by `rng`, the
/// two networks' passes on `threads`.
// Eight inputs, each its own concept (the networks, their optimisers, the action space, the
// data, the hyperparameters, threads, the minibatch size, the draw): a struct would only
// rename them.
#[allow(clippy::too_many_arguments)]
pub fn optimise(
    agent: &mut Agent,
    opt: Optimisers<'_>,
    space: &Space<'_>,
    rollout: &Rollout<'_>,
    args: &Stage2Args,
    threads: NetThreads,
    mb: usize,
    rng: &mut Pcg64,
) -> UpdateStats {
    let coefs = Coefs {
        clip: args.clip_coef,
        ent: args.ent_coef,
        vf: args.vf_coef,
    };
    let mut idx: Vec<usize> = (0..rollout.advantages.len()).collect();
    let mut stats = UpdateStats::default();
    for _epoch in 0..args.update_epochs {
        let (kl_before, nmb_before) = (stats.approx_kl, stats.minibatches);
        crate::stage1::shuffle(&mut idx, rng);
        for rows in idx.chunks(mb) {
            let stats_value_loss = stats.value_loss;
            let (mut actor, critic) = both(
                threads,
                || actor_gradient(agent, space, rollout, rows, &coefs, &mut stats),
                || critic_gradient(agent, rollout, rows, &coefs, stats_value_loss),
            );
            stats.value_loss = critic.loss_sum;
            let mut gc = critic.grad;
            clip_grad_norm(
                &mut [&mut actor.grad, &mut gc, &mut actor.log_std_grad],
                args.max_grad_norm,
            );
            let Agent {
                actor: net_a,
                critic: net_c,
                log_std,
                ..
            } = agent;
            both(
                threads,
                || {
                    opt.actor.step(&mut net_a.params, &actor.grad, 1e-5);
                    opt.log_std.step(log_std, &actor.log_std_grad, 1e-5);
                },
                || opt.critic.step(&mut net_c.params, &gc, 1e-5),
            );
            stats.minibatches += 1;
        }
        let epoch_kl =
            (stats.approx_kl - kl_before) / (stats.minibatches - nmb_before).max(1) as f64;
        if args.target_kl.is_some_and(|t| epoch_kl > t) {
            break;
        }
    }
    stats
}

struct ActorGradient {
    grad: Vec<f32>,
    log_std_grad: Vec<f32>,
}

/// dL/dθ of the actor (and the log-std) on the minibatch `rows`: the clipped surrogate on
/// per-minibatch normalised advantages minus the entropy bonus. Adds the minibatch's mean
/// policy loss, entropy, approximate KL and clip fraction to `stats`.
fn actor_gradient(
    agent: &Agent,
    space: &Space<'_>,
    rollout: &Rollout<'_>,
    rows: &[usize],
    c: &Coefs,
    stats: &mut UpdateStats,
) -> ActorGradient {
    let (b, bf) = (rows.len(), rows.len() as f32);
    let xa = rollout.actor_batch.gather(rows);
    let mut tape = Tape::default();
    let head = xa.forward(&agent.actor, rollout.actor_norm, &mut tape);
    let out_dim = head.len() / b.max(1);
    let advantages = normalised(rows.iter().map(|&r| rollout.advantages[r]).collect());
    let mut d_head = vec![0.0f32; b * out_dim];
    let mut d_logstd = vec![0.0f32; agent.log_std.len()];
    for (q, &r) in rows.iter().enumerate() {
        let hd = &head[q * out_dim..(q + 1) * out_dim];
        let lp = log_prob(space, &agent.log_std, hd, &rollout.actions[r * out_dim..]);
        let logratio = lp.logp - rollout.logp[r];
        let ratio = logratio.exp();
        stats.approx_kl += f64::from((ratio - 1.0) - logratio) / bf as f64;
        stats.clipfrac += f64::from(u8::from((ratio - 1.0).abs() > c.clip)) / bf as f64;
        let a = advantages[q];
        let l1 = -a * ratio;
        let l2 = -a * ratio.clamp(1.0 - c.clip, 1.0 + c.clip);
        stats.policy_loss += f64::from(l1.max(l2)) / bf as f64;
        stats.entropy += f64::from(lp.entropy) / bf as f64;
        // dL/dlogp of the surrogate (zero where the clipped branch is taken).
        let g = if l1 >= l2 { -a * ratio / bf } else { 0.0 };
        for j in 0..out_dim {
            d_head[q * out_dim + j] = g * lp.dlogp_head[j] - c.ent * lp.dent_head[j] / bf;
        }
        for (d, dlogp) in d_logstd.iter_mut().zip(&lp.dlogp_std) {
            *d += g * dlogp - c.ent / bf;
        }
    }
    let mut grad = vec![0.0f32; agent.actor.params.len()];
    xa.backward(&agent.actor, rollout.actor_norm, &tape, &d_head, &mut grad);
    ActorGradient {
        grad,
        log_std_grad: d_logstd,
    }
}

/// The advantages of one minibatch, zero mean and unit (sample) standard deviation.
fn normalised(mut a: Vec<f32>) -> Vec<f32> {
    let bf = a.len() as f32;
    let mean = a.iter().sum::<f32>() / bf;
    let sd = (a.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / (bf - 1.0).max(1.0)).sqrt();
    a.iter_mut().for_each(|v| *v = (*v - mean) / (sd + 1e-8));
    a
}

/// An action's log-probability under the current head, its gradients and the entropy.
struct LogProb {
    logp: f32,
    entropy: f32,
    dlogp_head: Vec<f32>,
    dlogp_std: Vec<f32>,
    dent_head: Vec<f32>,
}

/// `action` (the row's stored sample or code index) under the head `hd`.
fn log_prob(space: &Space<'_>, log_std: &[f32], hd: &[f32], action: &[f32]) -> LogProb {
    let out_dim = hd.len();
    let mut out = LogProb {
        logp: 0.0,
        entropy: 0.0,
        dlogp_head: vec![0.0; out_dim],
        dlogp_std: vec![0.0; log_std.len()],
        dent_head: vec![0.0; out_dim],
    };
    match space {
        Space::Gaussian { dim, .. } => {
            for j in 0..*dim {
                let s = log_std[j];
                let var = (2.0 * s).exp();
                let diff = action[j] - hd[j];
                out.logp += -diff * diff / (2.0 * var) - s - 0.918_938_5;
                out.dlogp_head[j] = diff / var;
                out.dlogp_std[j] = diff * diff / var - 1.0;
                out.entropy += s + 1.418_938_5;
            }
        }
        Space::Categorical { .. } => {
            let p = softmax(hd);
            let k = action[0] as usize;
            out.logp = p[k].max(1e-30).ln();
            let h: f32 = -p.iter().map(|p| p * p.max(1e-30).ln()).sum::<f32>();
            for (j, &pj) in p.iter().enumerate().take(out_dim) {
                out.dlogp_head[j] = f32::from(u8::from(j == k)) - pj;
                out.dent_head[j] = -pj * (pj.max(1e-30).ln() + h);
            }
            out.entropy = h;
        }
    }
    out
}

struct CriticGradient {
    grad: Vec<f32>,
    /// `loss_sum` plus the minibatch's mean clipped value loss, added row by row.
    loss_sum: f64,
}

/// dL/dθ of the critic on the minibatch `rows`: the clipped value loss, weighted by `vf`.
fn critic_gradient(
    agent: &Agent,
    rollout: &Rollout<'_>,
    rows: &[usize],
    c: &Coefs,
    mut loss_sum: f64,
) -> CriticGradient {
    let bf = rows.len() as f32;
    let xc = rollout.critic_batch.gather(rows);
    let mut tape = Tape::default();
    let v = xc.forward(&agent.critic, rollout.critic_norm, &mut tape);
    let mut dv = vec![0.0f32; rows.len()];
    for (q, &r) in rows.iter().enumerate() {
        let (vo, ret) = (rollout.values[r], rollout.returns[r]);
        let vc = vo + (v[q] - vo).clamp(-c.clip, c.clip);
        let (lu, lc) = ((v[q] - ret).powi(2), (vc - ret).powi(2));
        loss_sum += f64::from(0.5 * lu.max(lc)) / bf as f64;
        let inside = ((v[q] - vo).abs() < c.clip) as u8 as f32;
        dv[q] = c.vf / bf
            * if lu >= lc {
                v[q] - ret
            } else {
                (vc - ret) * inside
            };
    }
    let mut grad = vec![0.0f32; agent.critic.params.len()];
    xc.backward(&agent.critic, rollout.critic_norm, &tape, &dv, &mut grad);
    CriticGradient { grad, loss_sum }
}
