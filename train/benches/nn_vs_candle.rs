//! The training framework choice, measured: one training step (forward, MSE loss over all
//! outputs, backward, Adam β = (0.9, 0.999), lr 1e-3) of the same MLP on the same batch in the
//! hand-written `phantom_train::nn` and in candle, in one run, for the network sizes Stage I and
//! Stage II train; prints both and the ratio.
//!
//! Sizes: Stage I encoder `[16, 128, 128, 8]` (input = past actions, body velocities, future
//! reference; output μ and log σ² of a 4-d latent) and decoder `[4, 128, 128, 2]` on
//! minibatches of 256; Stage II actors `[obs, 64, 64, 4]` on PPO minibatches of
//! 16 envs × 128 steps / 4 = 512, for the waypoint (obs 2) and the grid tasks (obs 3 × 24 × 24).
//! Both use f32 and tanh. candle multithreads its matmuls (`RAYON_NUM_THREADS`, default all
//! cores); ours is single-threaded; the thread count is printed.
//!
//! `cargo bench -p phantom_train --bench nn_vs_candle`
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use phantom_train::dataset::INPUT_DIM;
use phantom_train::nn::{Act, Adam, Net, Tape};
use phantom_train::tasks::{grid_geometry, training_grid};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// One measured case: widths, batch, steps timed (after as many warm-up steps).
struct Case {
    name: &'static str,
    sizes: Vec<usize>,
    batch: usize,
    steps: usize,
}

fn ours(c: &Case, x: &[f32], y: &[f32]) -> f64 {
    let mut rng = Pcg64::seed_from_u64(1);
    let mut net = Net::new(&c.sizes, Act::Tanh, 1.0, &mut rng);
    let mut opt = Adam::new(net.params.len(), 1e-3);
    let out_n = y.len() as f32;
    let mut step = || {
        let mut tape = Tape::default();
        let out = net.forward(x, c.batch, &mut tape);
        let d: Vec<f32> = out
            .iter()
            .zip(y)
            .map(|(a, b)| 2.0 * (a - b) / out_n)
            .collect();
        let mut g = vec![0.0; net.params.len()];
        net.backward(&tape, &d, &mut g);
        opt.step(&mut net.params, &g, 1e-8);
    };
    (0..c.steps).for_each(|_| step());
    let t = Instant::now();
    (0..c.steps).for_each(|_| step());
    t.elapsed().as_secs_f64() / c.steps as f64
}

fn candle(c: &Case, x: &[f32], y: &[f32]) -> candle_core::Result<f64> {
    let dev = Device::Cpu;
    let out = c.sizes[c.sizes.len() - 1];
    let x = Tensor::from_slice(x, (c.batch, c.sizes[0]), &dev)?;
    let y = Tensor::from_slice(y, (c.batch, out), &dev)?;
    let mut vars = Vec::new();
    for w in c.sizes.windows(2) {
        let b = 1.0 / (w[0] as f32).sqrt();
        vars.push(Var::rand(-b, b, (w[0], w[1]), &dev)?);
        vars.push(Var::rand(-b, b, (1, w[1]), &dev)?);
    }
    let mut m: Vec<Tensor> = vars
        .iter()
        .map(|v| v.zeros_like())
        .collect::<Result<_, _>>()?;
    let mut s: Vec<Tensor> = vars
        .iter()
        .map(|v| v.zeros_like())
        .collect::<Result<_, _>>()?;
    let layers = c.sizes.len() - 1;
    let mut step = |t: i32| -> candle_core::Result<()> {
        let mut h = x.clone();
        for l in 0..layers {
            h = h
                .matmul(vars[2 * l].as_tensor())?
                .broadcast_add(vars[2 * l + 1].as_tensor())?;
            if l + 1 < layers {
                h = h.tanh()?;
            }
        }
        let loss = (h - &y)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        let (c1, c2) = (1.0 - 0.9f64.powi(t), 1.0 - 0.999f64.powi(t));
        for (k, v) in vars.iter().enumerate() {
            let g = grads
                .get(v)
                .ok_or_else(|| candle_core::Error::Msg("no gradient".into()))?;
            m[k] = ((&m[k] * 0.9)? + (g * 0.1)?)?;
            s[k] = ((&s[k] * 0.999)? + (g.sqr()? * 0.001)?)?;
            let upd = ((&m[k] / c1)? / ((&s[k] / c2)?.sqrt()? + 1e-8)?)?;
            v.set(&(v.as_tensor() - (upd * 1e-3)?)?)?;
        }
        Ok(())
    };
    for t in 1..=c.steps {
        step(t as i32)?;
    }
    let t0 = Instant::now();
    for t in c.steps + 1..=2 * c.steps {
        step(t as i32)?;
    }
    Ok(t0.elapsed().as_secs_f64() / c.steps as f64)
}

fn main() {
    let g = grid_geometry(&training_grid());
    let grid_obs = (g.channels * g.cells_x * g.cells_y) as usize;
    let cases = [
        Case {
            name: "Stage I encoder",
            sizes: vec![INPUT_DIM, 128, 128, 8],
            batch: 256,
            steps: 200,
        },
        Case {
            name: "Stage I decoder",
            sizes: vec![4, 128, 128, 2],
            batch: 256,
            steps: 200,
        },
        Case {
            name: "Stage II actor, waypoint",
            sizes: vec![2, 64, 64, 4],
            batch: 512,
            steps: 200,
        },
        Case {
            name: "Stage II actor, grid tasks",
            sizes: vec![grid_obs, 64, 64, 4],
            batch: 512,
            steps: 20,
        },
    ];
    println!(
        "forward + MSE backward + Adam, per step (f32; candle on {} thread(s), ours on 1):",
        candle_core::utils::get_num_threads()
    );
    for c in &cases {
        let mut rng = Pcg64::seed_from_u64(2);
        let out = c.sizes[c.sizes.len() - 1];
        let x: Vec<f32> = (0..c.batch * c.sizes[0])
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let y: Vec<f32> = (0..c.batch * out)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let a = ours(c, &x, &y);
        let b = candle(c, &x, &y).expect("candle step");
        println!(
            "  {:<28} {:?} batch {:>3}: phantom_train::nn {:8.3} ms, candle-core 0.11 {:8.3} ms, candle / ours = {:.2}",
            c.name,
            c.sizes,
            c.batch,
            a * 1e3,
            b * 1e3,
            b / a
        );
    }
}
