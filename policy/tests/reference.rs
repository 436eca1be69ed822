//! tract against the plain-Rust reference forward pass of the same weights, every variant.

use phantom_policy::fixtures::{random_obs, Fixture, FixtureSizes};
use phantom_policy::{Policy, SplitMix64, Variant};

const TOL: f32 = 1e-5;

fn check(variant: Variant, conditioned: bool) {
    let f = Fixture::new(variant, conditioned, &FixtureSizes::small(), 42);
    let mut policy = if variant == Variant::Direct {
        Policy::from_single_bytes(&f.encoder_bytes(), &f.config)
    } else {
        Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &f.config)
    }
    .unwrap_or_else(|e| panic!("{variant:?} conditioned={conditioned}: load failed: {e}"));
    let mut rng = SplitMix64::new(7);
    let mut worst = 0.0f32;
    for _ in 0..200 {
        let obs = random_obs(&mut rng, &f.config);
        let last = [rng.uniform(-1.0, 1.0), rng.uniform(-1.5, 1.5)];
        let out = policy.step(&obs, last).expect("step");
        let (vw, latent, idx) = f.reference_step(&obs, last);
        assert_eq!(out.code_index, idx, "{variant:?}: codeword choice differs");
        worst = worst
            .max((out.v_m_s - vw[0]).abs())
            .max((out.omega_rad_s - vw[1]).abs());
        assert_eq!(policy.latent().len(), latent.len());
        for (a, b) in policy.latent().iter().zip(&latent) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(
        worst <= TOL,
        "{variant:?} conditioned={conditioned}: max |tract - reference| = {worst:e} > {TOL:e}"
    );
}

#[test]
fn lpc_matches_reference() {
    check(Variant::Lpc, false);
}

#[test]
fn lpc_conditioned_matches_reference() {
    check(Variant::Lpc, true);
}

#[test]
fn vq_lpc_matches_reference() {
    check(Variant::VqLpc, false);
}

#[test]
fn vq_lpc_conditioned_matches_reference() {
    check(Variant::VqLpc, true);
}

#[test]
fn direct_policy_matches_reference() {
    check(Variant::Direct, false);
}
