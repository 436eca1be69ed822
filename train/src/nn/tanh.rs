//! tanh as a rational function, for the sparse passes' hidden layers.
//!
//! Why: libm's `tanhf` (through `expm1f`) was 28 % of a sparse Stage II run on the grid tasks
//! (`perf record` of `phantom train stage2 --task under-canopy`, 2026-12-22): every row of
//! every minibatch of every epoch passes 64 + 64 activations of each network through it, one
//! call at a time. A rational function is plain multiplies, adds and one divide, which the
//! compiler vectorises over a layer's outputs.
//!
//! The approximation is Eigen's `generic_fast_tanh_float`: the inputs clamped to ±7.905 (where
//! tanh rounds to ±1 in f32), tanh(x) ≈ x · P(x²) / Q(x²) with P of degree 6 and Q of degree 3,
//! and x itself below |x| = 0.0004. Its error is within a few units in the last place of
//! f32 (the test below bounds it against f64's tanh), the size of the rounding the sparse and
//! the dense passes already differ by. It is f32 arithmetic in a fixed order and no library
//! call, so it gives the same bytes on every machine (libm's may not).

/// Below this |x|, tanh(x) = x in f32.
const TINY: f32 = 0.0004;
/// Beyond this |x|, tanh(x) rounds to ±1 in f32.
const CLAMP: f32 = 7.905_311;
/// P's coefficients, x¹ to x¹³.
const ALPHA: [f32; 7] = [
    4.893_524_6e-3,
    6.372_619_3e-4,
    1.485_722_35e-5,
    5.122_297_3e-8,
    -8.604_672e-11,
    2.000_188e-13,
    -2.760_768_4e-16,
];
/// Q's coefficients, x⁰ to x⁶.
const BETA: [f32; 4] = [4.893_525e-3, 2.268_434_7e-3, 1.185_347_1e-4, 1.198_258_4e-6];

/// tanh(x), within a few ulps.
#[inline]
pub fn tanh(x: f32) -> f32 {
    let c = x.clamp(-CLAMP, CLAMP);
    let x2 = c * c;
    let mut p = ALPHA[6];
    for a in ALPHA[..6].iter().rev() {
        p = x2 * p + a;
    }
    let p = c * p;
    let q = ((x2 * BETA[3] + BETA[2]) * x2 + BETA[1]) * x2 + BETA[0];
    if x.abs() < TINY {
        x
    } else {
        p / q
    }
}

/// [`tanh`] of every element, in place.
pub fn tanh_in_place(y: &mut [f32]) {
    y.iter_mut().for_each(|v| *v = tanh(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rational_tanh_is_within_a_few_ulps_of_tanh() {
        // Two million points over ±12 (past the clamp), and the places where it switches.
        let mut xs: Vec<f32> = (0..=2_000_000)
            .map(|k| -12.0 + 24.0 * k as f32 / 2_000_000.0)
            .collect();
        xs.extend([
            0.0,
            -0.0,
            TINY,
            -TINY,
            CLAMP,
            -CLAMP,
            1e-30,
            f32::MIN_POSITIVE,
        ]);
        let mut worst = (0.0f64, 0.0f32);
        for x in xs {
            let want = f64::from(x).tanh();
            let got = f64::from(tanh(x));
            // Error in units of the last place of the f32 result.
            let ulp = f64::from(f32::EPSILON) * want.abs().max(f64::from(f32::MIN_POSITIVE));
            let err = (got - want).abs() / ulp;
            if err > worst.0 {
                worst = (err, x);
            }
            assert_eq!(tanh(-x), -tanh(x), "odd at {x}");
        }
        assert!(worst.0 <= 4.0, "{} ulp at x = {}", worst.0, worst.1);
        assert_eq!(tanh(20.0), 1.0);
        assert_eq!(tanh(-20.0), -1.0);
    }

    #[test]
    fn in_place_is_elementwise() {
        let mut y = [0.3f32, -2.0, 9.0];
        tanh_in_place(&mut y);
        assert_eq!(y, [tanh(0.3), tanh(-2.0), tanh(9.0)]);
    }
}
