//! The training framework choice, measured: one Stage I-sized MLP training step (forward,
//! MSE loss, backward, Adam) in the hand-written `phantom_train::nn` and in candle, same
//! sizes, same batch, in one run; prints both and the ratio.
//!
//! `cargo bench -p phantom_train --features candle --bench nn_vs_candle`
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use phantom_train::nn::{Act, Adam, Net, Tape};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

const SIZES: [usize; 4] = [16, 128, 128, 2];
const BATCH: usize = 256;
const STEPS: usize = 200;

fn ours(x: &[f32], y: &[f32]) -> f64 {
    let mut rng = Pcg64::seed_from_u64(1);
    let mut net = Net::new(&SIZES, Act::Tanh, 1.0, &mut rng);
    let mut opt = Adam::new(net.params.len(), 1e-3);
    let t = Instant::now();
    for _ in 0..STEPS {
        let mut tape = Tape::default();
        let out = net.forward(x, BATCH, &mut tape);
        let d: Vec<f32> = out
            .iter()
            .zip(y)
            .map(|(a, b)| 2.0 * (a - b) / (BATCH * 2) as f32)
            .collect();
        let mut g = vec![0.0; net.params.len()];
        net.backward(&tape, &d, &mut g);
        opt.step(&mut net.params, &g, 1e-8);
    }
    t.elapsed().as_secs_f64() / STEPS as f64
}

fn candle(x: &[f32], y: &[f32]) -> candle_core::Result<f64> {
    let dev = Device::Cpu;
    let x = Tensor::from_slice(x, (BATCH, SIZES[0]), &dev)?;
    let y = Tensor::from_slice(y, (BATCH, 2), &dev)?;
    let mut vars = Vec::new();
    for w in SIZES.windows(2) {
        let b = 1.0 / (w[0] as f64).sqrt();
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
    let t = Instant::now();
    for step in 1..=STEPS {
        let mut h = x.clone();
        for l in 0..3 {
            h = h
                .matmul(vars[2 * l].as_tensor())?
                .broadcast_add(vars[2 * l + 1].as_tensor())?;
            if l < 2 {
                h = h.tanh()?;
            }
        }
        let loss = (h - &y)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        let (c1, c2) = (
            1.0 - 0.9f64.powi(step as i32),
            1.0 - 0.999f64.powi(step as i32),
        );
        for (k, v) in vars.iter().enumerate() {
            let g = grads.get(v).expect("grad");
            m[k] = ((&m[k] * 0.9)? + (g * 0.1)?)?;
            s[k] = ((&s[k] * 0.999)? + (g.sqr()? * 0.001)?)?;
            let upd = ((&m[k] / c1)? / ((&s[k] / c2)?.sqrt()? + 1e-8)?)?;
            v.set(&(v.as_tensor() - (upd * 1e-3)?)?)?;
        }
    }
    let _ = DType::F32;
    Ok(t.elapsed().as_secs_f64() / STEPS as f64)
}

fn main() {
    let mut rng = Pcg64::seed_from_u64(2);
    let x: Vec<f32> = (0..BATCH * SIZES[0])
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let y: Vec<f32> = (0..BATCH * 2)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    // Warm up both, then measure.
    let _ = (ours(&x, &y), candle(&x, &y));
    let a = ours(&x, &y);
    let b = candle(&x, &y).expect("candle step");
    println!("MLP {SIZES:?}, batch {BATCH}, forward+backward+Adam per step:");
    println!("  phantom_train::nn  {:8.3} ms", a * 1e3);
    println!("  candle-core 0.11   {:8.3} ms", b * 1e3);
    println!("  ratio candle / ours = {:.2}", b / a);
}
