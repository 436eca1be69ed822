//! Whiteness and correlation tests on residuals that come in segments (windows).
//!
//! Sample autocorrelation at lag k over pairs inside a segment, after removing the mean:
//! `ρ_k = Σ (e_t − ē)(e_{t+k} − ē) / Σ (e_t − ē)²`. Under whiteness `ρ_k ≈ N(0, 1/N)`, so the
//! 95 % bound is `±1.96/√N`. Ljung–Box: `Q = N(N+2) Σ_{k=1..K} ρ_k²/(N−k)`, χ² with K degrees
//! of freedom under whiteness; p = P(χ²_K > Q). Cross-correlation of the residual with a signal
//! s at lag k (k > 0: the signal leads): `ρ_es(k) = Σ ẽ_t s̃_{t−k} / √(Σẽ² Σs̃²)`, same bound.

/// Mean over all segments.
fn mean(x: &[Vec<f64>]) -> f64 {
    let n: usize = x.iter().map(Vec::len).sum();
    if n == 0 {
        return 0.0;
    }
    x.iter().flatten().sum::<f64>() / n as f64
}

/// Total number of samples.
pub fn count(x: &[Vec<f64>]) -> usize {
    x.iter().map(Vec::len).sum()
}

/// Autocorrelation at lags `1..=max_lag` (0 for a constant series).
pub fn autocorrelation(x: &[Vec<f64>], max_lag: usize) -> Vec<f64> {
    cross_correlation_at(x, x, 1..=max_lag as i64)
}

/// Cross-correlation of `e` with `s` at each lag of `lags` (k > 0: `s` leads `e`).
pub fn cross_correlation_at(
    e: &[Vec<f64>],
    s: &[Vec<f64>],
    lags: impl Iterator<Item = i64>,
) -> Vec<f64> {
    let (me, ms) = (mean(e), mean(s));
    let ve: f64 = e.iter().flatten().map(|x| (x - me).powi(2)).sum();
    let vs: f64 = s.iter().flatten().map(|x| (x - ms).powi(2)).sum();
    let denom = (ve * vs).sqrt();
    lags.map(|k| {
        if denom <= 0.0 {
            return 0.0;
        }
        let mut acc = 0.0;
        for (es, ss) in e.iter().zip(s) {
            let n = es.len().min(ss.len()) as i64;
            for t in 0..n {
                let u = t - k;
                if (0..n).contains(&u) {
                    acc += (es[t as usize] - me) * (ss[u as usize] - ms);
                }
            }
        }
        acc / denom
    })
    .collect()
}

/// Ljung–Box Q and its p-value from the autocorrelations `rho` (lags 1..) of `n` samples.
pub fn ljung_box(rho: &[f64], n: usize) -> (f64, f64) {
    let nf = n as f64;
    let q = nf
        * (nf + 2.0)
        * rho
            .iter()
            .enumerate()
            .map(|(i, r)| r * r / (nf - (i + 1) as f64).max(1.0))
            .sum::<f64>();
    (q, chi2_sf(q, rho.len() as f64))
}

/// P(χ²_k > x) = Q(k/2, x/2), the regularised upper incomplete gamma function.
pub fn chi2_sf(x: f64, k: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    gamma_q(0.5 * k, 0.5 * x)
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos, g = 7, n = 9 (|error| < 1e-13 for x > 0).
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

fn gamma_q(a: f64, x: f64) -> f64 {
    let lg = ln_gamma(a);
    if x < a + 1.0 {
        // Series for P.
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (1.0 - sum * (-x + a * x.ln() - lg).exp()).clamp(0.0, 1.0)
    } else {
        // Continued fraction for Q (modified Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ((-x + a * x.ln() - lg).exp() * h).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    #[test]
    fn chi2_matches_tables() {
        // χ²₁(3.841) = 0.05, χ²₁₀(18.307) = 0.05, χ²₂₀(37.566) = 0.01, χ²₂(x) = e^{−x/2}.
        assert!((chi2_sf(3.841_458_8, 1.0) - 0.05).abs() < 1e-6);
        assert!((chi2_sf(18.307_038, 10.0) - 0.05).abs() < 1e-6);
        assert!((chi2_sf(37.566_235, 20.0) - 0.01).abs() < 1e-6);
        assert!((chi2_sf(3.0, 2.0) - (-1.5f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn white_noise_passes_and_ar1_fails() {
        let mut rng = Pcg64::seed_from_u64(3);
        let white: Vec<Vec<f64>> = (0..10)
            .map(|_| (0..200).map(|_| rng.random::<f64>() - 0.5).collect())
            .collect();
        let n = count(&white);
        let (_, p) = ljung_box(&autocorrelation(&white, 20), n);
        assert!(p > 0.01, "white p = {p}");
        let ar: Vec<Vec<f64>> = white
            .iter()
            .map(|s| {
                let mut y = 0.0;
                s.iter()
                    .map(|e| {
                        y = 0.5 * y + e;
                        y
                    })
                    .collect()
            })
            .collect();
        let rho = autocorrelation(&ar, 20);
        assert!((rho[0] - 0.5).abs() < 0.06, "{}", rho[0]);
        assert!(ljung_box(&rho, n).1 < 1e-6);
        // Cross-correlation finds a delayed copy at its lag.
        let delayed: Vec<Vec<f64>> = white
            .iter()
            .map(|s| {
                (0..s.len())
                    .map(|t| if t >= 3 { s[t - 3] } else { 0.0 })
                    .collect()
            })
            .collect();
        let cc = cross_correlation_at(&delayed, &white, -5..=5);
        let best = (0..11)
            .max_by(|&a, &b| cc[a].total_cmp(&cc[b]))
            .unwrap_or(0);
        assert_eq!(best as i64 - 5, 3);
    }
}
