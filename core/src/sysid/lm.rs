//! Levenberg–Marquardt for box-bounded nonlinear least squares with a numeric Jacobian.
//!
//! Minimises `½‖r(θ)‖²` for `θ ∈ [lo, hi]`. Each iteration builds the forward-difference
//! Jacobian `J_ij ≈ (r_i(θ + h_j e_j) − r_i(θ))/h_j` (`h_j = 1e-4·scale_j`, stepped inwards at
//! an upper bound), solves `(JᵀJ + λ·(diag JᵀJ + ε·I)) δ = −Jᵀr` (Cholesky), projects
//! `θ + δ` onto the box and keeps it if the cost fell (then λ /= 3, else λ *= 4). Stops when the
//! relative cost decrease falls below `1e-7`, the step below `1e-7·scale`, or after the
//! iteration budget; the outcome is a status, not an error.
use nalgebra::{DMatrix, DVector};

/// One bounded parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
    /// Typical size (finite-difference step and convergence test).
    pub scale: f64,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Relative cost decrease or step below tolerance.
    Converged,
    /// Iteration budget used up.
    IterationLimit,
    /// The damped normal equations could not be solved.
    Singular,
}

/// The result.
#[derive(Debug, Clone, PartialEq)]
pub struct LmResult {
    /// Best parameters found.
    pub theta: Vec<f64>,
    /// `‖r‖²` there.
    pub cost: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Why it stopped.
    pub status: Status,
}

/// Runs LM on `residual` from `theta0`.
pub fn minimize(
    mut residual: impl FnMut(&[f64]) -> Vec<f64>,
    theta0: &[f64],
    bounds: &[Bound],
    max_iterations: usize,
) -> LmResult {
    let p = theta0.len();
    let clamp = |t: &mut [f64]| {
        for (x, b) in t.iter_mut().zip(bounds) {
            *x = x.clamp(b.lo, b.hi);
        }
    };
    let mut theta = theta0.to_vec();
    clamp(&mut theta);
    let mut r = residual(&theta);
    let sq = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    let mut cost = sq(&r);
    let mut lambda = 1e-2;
    let mut status = Status::IterationLimit;
    let mut it = 0;
    if p == 0 || r.is_empty() {
        return LmResult {
            theta,
            cost,
            iterations: 0,
            status: Status::Converged,
        };
    }
    while it < max_iterations {
        it += 1;
        let m = r.len();
        let mut jac = DMatrix::<f64>::zeros(m, p);
        for j in 0..p {
            let mut h = 1e-4 * bounds[j].scale;
            let mut t = theta.clone();
            if t[j] + h > bounds[j].hi {
                h = -h;
            }
            t[j] += h;
            let rj = residual(&t);
            for i in 0..m.min(rj.len()) {
                jac[(i, j)] = (rj[i] - r[i]) / h;
            }
        }
        let rv = DVector::from_column_slice(&r);
        let jtj = jac.transpose() * &jac;
        let g = jac.transpose() * rv;
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..p {
                a[(d, d)] += lambda * (jtj[(d, d)] + 1e-9 * (1.0 + jtj[(d, d)]));
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let delta = chol.solve(&(-&g));
            let mut t: Vec<f64> = theta.iter().zip(delta.iter()).map(|(a, b)| a + b).collect();
            clamp(&mut t);
            let step_small = t
                .iter()
                .zip(&theta)
                .zip(bounds)
                .all(|((a, b), bd)| (a - b).abs() <= 1e-7 * bd.scale);
            if step_small {
                return LmResult {
                    theta,
                    cost,
                    iterations: it,
                    status: Status::Converged,
                };
            }
            let rt = residual(&t);
            let ct = sq(&rt);
            if ct < cost {
                let rel = (cost - ct) / cost.max(1e-300);
                theta = t;
                r = rt;
                cost = ct;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                if rel < 1e-7 {
                    return LmResult {
                        theta,
                        cost,
                        iterations: it,
                        status: Status::Converged,
                    };
                }
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            status = if lambda > 1e8 {
                Status::Converged
            } else {
                Status::Singular
            };
            break;
        }
    }
    LmResult {
        theta,
        cost,
        iterations: it,
        status,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_an_exponential_and_respects_bounds() {
        let ts: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = ts.iter().map(|t| 2.0 * (-0.7 * t).exp()).collect();
        let res = |th: &[f64]| -> Vec<f64> {
            ts.iter()
                .zip(&y)
                .map(|(t, y)| th[0] * (-th[1] * t).exp() - y)
                .collect()
        };
        let b = [Bound {
            lo: 0.0,
            hi: 10.0,
            scale: 1.0,
        }; 2];
        let out = minimize(res, &[1.0, 0.1], &b, 100);
        assert!(
            (out.theta[0] - 2.0).abs() < 1e-6 && (out.theta[1] - 0.7).abs() < 1e-6,
            "{out:?}"
        );
        let b = [
            Bound {
                lo: 0.0,
                hi: 1.5,
                scale: 1.0,
            },
            Bound {
                lo: 0.0,
                hi: 10.0,
                scale: 1.0,
            },
        ];
        let out = minimize(res, &[1.0, 0.1], &b, 100);
        assert_eq!(out.theta[0], 1.5);
    }
}
