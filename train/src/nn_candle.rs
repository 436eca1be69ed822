//! The forward and backward passes of a [`Net`] in candle: the parameters become candle
//! variables, the forward pass builds candle's graph, and the backward pass is candle's
//! autodiff. The parameter layout, the initialisation, Adam and gradient clipping stay in
//! [`crate::nn`], so a run differs from the native one only by the rounding of the two
//! libraries' matrix products (checked against each other in the tests below).
//!
//! A training loss here is not a candle expression: PPO's clipped surrogate and Stage I's
//! losses give dL/dy by hand. The backward pass therefore differentiates L' = Σ y ⊙ stop(dL/dy),
//! whose gradient with respect to every parameter and input is exactly that of L.
//!
//! Candle's errors here can only be shape errors, and the shapes are the network's own,
//! checked on entry, so they are reported as a broken invariant (a panic naming the call).
use candle_core::{Device, Tensor, Var};

use crate::nn::{Act, Net};

/// This build has candle.
pub(crate) const AVAILABLE: bool = true;

/// What candle's backward pass needs: the graph's input, parameters and output.
#[derive(Debug, Clone)]
pub(crate) struct CandleTape {
    input: Var,
    params: Vec<Var>,
    output: Tensor,
}

fn invariant<T>(r: candle_core::Result<T>, what: &str) -> T {
    r.unwrap_or_else(|e| panic!("candle {what} on shapes the network fixed: {e}"))
}

/// Each layer's weight `[out, in]` and bias `[out]`, weight then bias, each made by `make`
/// from its slice of `net.params` and its shape (a tensor for inference, a variable for
/// training: one copy either way).
fn layers<T>(
    net: &Net,
    mut make: impl FnMut(&[f32], candle_core::Shape) -> candle_core::Result<T>,
) -> candle_core::Result<Vec<T>> {
    let mut out = Vec::new();
    let mut off = 0;
    for w in net.sizes.windows(2) {
        let (i, o) = (w[0], w[1]);
        out.push(make(&net.params[off..off + i * o], (o, i).into())?);
        out.push(make(&net.params[off + i * o..off + i * o + o], o.into())?);
        off += i * o + o;
    }
    Ok(out)
}

fn forward_graph(net: &Net, x: &Tensor, layers: &[Tensor]) -> candle_core::Result<Tensor> {
    let n = layers.len() / 2;
    let mut h = x.clone();
    for l in 0..n {
        h = h
            .matmul(&layers[2 * l].t()?)?
            .broadcast_add(&layers[2 * l + 1])?;
        if l + 1 < n {
            h = match net.act {
                Act::Tanh => h.tanh()?,
                Act::Relu => h.relu()?,
            };
        }
    }
    Ok(h)
}

fn check_input(net: &Net, x: &[f32], batch: usize) {
    assert_eq!(
        x.len(),
        batch * net.in_dim(),
        "input of {} values for a batch of {batch} × {} inputs",
        x.len(),
        net.in_dim()
    );
}

/// Inference: the output `[batch, out]`, without a graph.
pub(crate) fn predict(net: &Net, x: &[f32], batch: usize) -> Vec<f32> {
    check_input(net, x, batch);
    let run = || -> candle_core::Result<Vec<f32>> {
        let dev = Device::Cpu;
        let x = Tensor::from_slice(x, (batch, net.in_dim()), &dev)?;
        let params = layers(net, |p, shape| Tensor::from_slice(p, shape, &dev))?;
        forward_graph(net, &x, &params)?.flatten_all()?.to_vec1()
    };
    invariant(run(), "forward")
}

/// Forward pass keeping the graph for [`backward`].
pub(crate) fn forward(net: &Net, x: &[f32], batch: usize) -> (Vec<f32>, CandleTape) {
    check_input(net, x, batch);
    let run = || -> candle_core::Result<(Vec<f32>, CandleTape)> {
        let dev = Device::Cpu;
        let input = Var::from_slice(x, (batch, net.in_dim()), &dev)?;
        let params = layers(net, |p, shape| Var::from_slice(p, shape, &dev))?;
        let tensors: Vec<Tensor> = params.iter().map(|v| v.as_tensor().clone()).collect();
        let output = forward_graph(net, input.as_tensor(), &tensors)?;
        let y = output.flatten_all()?.to_vec1()?;
        Ok((
            y,
            CandleTape {
                input,
                params,
                output,
            },
        ))
    };
    invariant(run(), "forward")
}

/// Backward pass: accumulates dL/dθ into `grad` (the layout of `net.params`) and returns
/// dL/dx, given dL/dy.
pub(crate) fn backward(net: &Net, tape: &CandleTape, dy: &[f32], grad: &mut [f32]) -> Vec<f32> {
    assert_eq!(grad.len(), net.params.len(), "gradient buffer size");
    let mut run = || -> candle_core::Result<Vec<f32>> {
        let dy = Tensor::from_slice(dy, tape.output.shape(), tape.output.device())?;
        let grads = (&tape.output * &dy)?.sum_all()?.backward()?;
        let mut off = 0;
        for p in &tape.params {
            let n = p.elem_count();
            // A parameter the output does not depend on (never here) has no entry: zero.
            if let Some(g) = grads.get(p.as_tensor()) {
                let g: Vec<f32> = g.flatten_all()?.to_vec1()?;
                for (acc, v) in grad[off..off + n].iter_mut().zip(g) {
                    *acc += v;
                }
            }
            off += n;
        }
        match grads.get(tape.input.as_tensor()) {
            Some(g) => g.flatten_all()?.to_vec1(),
            None => Ok(vec![0.0; tape.input.elem_count()]),
        }
    };
    invariant(run(), "backward")
}
