//! Exported models: the tract runtime (`phantom_policy::Policy`, what the nodes run) and the
//! training framework's forward pass agree within 1e-5 on 1,000 random inputs, for every
//! variant, with the observation normalisation baked into the encoder.
use phantom_policy::{Policy, Task, Variant};
use phantom_train::controller::{Controller, Variant as V};
use phantom_train::eval::probe_config;
use phantom_train::export;
use phantom_train::nn::{Act, Backend, Net};
use phantom_train::stage1::nearest;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

fn controller(variant: V, conditioned: bool, rng: &mut Pcg64) -> Controller {
    let d = 4;
    let k = 16;
    Controller {
        variant,
        conditioned,
        latent_dim: d,
        codebook: if variant == V::VqLpc {
            (0..k * d).map(|_| rng.random_range(-1.0..1.0)).collect()
        } else {
            Vec::new()
        },
        decoder: Net::new(
            &[d + if conditioned { 2 } else { 0 }, 32, 32, 2],
            Act::Tanh,
            1.0,
            rng,
        ),
        action_scale: [1.2, 3.0],
        expert_actions: vec![[0.5, 0.0]],
        ood_threshold: 0.1,
    }
}

#[test]
fn tract_matches_training_forward_on_1000_inputs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut rng = Pcg64::seed_from_u64(7);
    for (variant, conditioned, task) in [
        (V::Lpc, false, Task::WAYPOINT),
        (V::VqLpc, false, Task::WAYPOINT),
        (V::Lpc, true, Task::UNDER_CANOPY),
        (V::VqLpc, true, Task::ROW_CHANGE),
    ] {
        let c = controller(variant, conditioned, &mut rng);
        let cfg = probe_config(task, variant.contract(), conditioned);
        let out = if variant == V::Lpc {
            c.latent_dim
        } else {
            c.codebook_size()
        };
        let actor = Net::new(&[cfg.obs_dim, 64, 64, out], Act::Tanh, 1.0, &mut rng);
        let mean: Vec<f32> = (0..cfg.obs_dim)
            .map(|_| rng.random_range(-0.5..0.5))
            .collect();
        let std: Vec<f32> = (0..cfg.obs_dim)
            .map(|_| rng.random_range(0.2..2.0))
            .collect();
        let baked = actor.with_input_normalization(&mean, &std);
        let grid = cfg.grid;
        let (enc, dec) = (
            dir.path().join("encoder.onnx"),
            dir.path().join("decoder.onnx"),
        );
        export::write_encoder(&baked, &export::encoder_contract(&c, task, grid), &enc)
            .expect("write encoder");
        export::write_decoder(&c, &dec).expect("write decoder");
        let mut policy = Policy::load(&enc, &dec, &cfg).expect("load");
        assert_eq!(policy.variant(), variant.contract());
        // The training side on both network backends: normalise, actor, decode.
        let on_candle = {
            let mut c = c.clone();
            c.decoder = c.decoder.clone().on(Backend::Candle);
            (actor.clone().on(Backend::Candle), c)
        };
        let mut worst = [0.0f32; 2];
        for _ in 0..1000 {
            let obs: Vec<f32> = (0..cfg.obs_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let last = [rng.random_range(-1.0..1.0), rng.random_range(-3.0..3.0)];
            let got = policy.step(&obs, last).expect("step");
            let xn: Vec<f32> = obs
                .iter()
                .enumerate()
                .map(|(j, v)| (v - mean[j]) / std[j])
                .collect();
            for (b, (actor, c)) in [(&actor, &c), (&on_candle.0, &on_candle.1)]
                .into_iter()
                .enumerate()
            {
                let head = actor.predict(&xn, 1);
                let a_prev = [last[0] / c.action_scale[0], last[1] / c.action_scale[1]];
                let raw = if variant == V::Lpc {
                    c.decode(&head, a_prev)
                } else {
                    let k = head
                        .iter()
                        .enumerate()
                        .fold(0, |b, (j, v)| if *v > head[b] { j } else { b });
                    assert_eq!(got.code_index, Some(k));
                    let _ = nearest; // (Stage I picks codes by distance; Stage II by logits.)
                    c.decode_code(k, a_prev)
                };
                for (r, g) in raw.iter().zip(&got.raw_action) {
                    worst[b] = worst[b].max((r - g).abs());
                }
            }
        }
        assert!(
            worst.iter().all(|w| *w < 1e-5),
            "{variant:?} conditioned={conditioned}: max |Δ| native {}, candle {}",
            worst[0],
            worst[1]
        );
        assert_ne!(policy.variant(), Variant::Direct);
    }
}

#[test]
fn direct_policy_matches_training_forward() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut rng = Pcg64::seed_from_u64(8);
    let cfg = probe_config(Task::UNDER_CANOPY, Variant::Direct, false);
    let actor = Net::new(&[cfg.obs_dim, 64, 64, 2], Act::Tanh, 1.0, &mut rng);
    let path = dir.path().join("policy.onnx");
    export::write_direct(
        &actor,
        &export::direct_contract(Task::UNDER_CANOPY, cfg.grid, [1.2, 3.0]),
        &path,
    )
    .expect("write");
    let mut policy = Policy::load_single(&path, &cfg).expect("load");
    for _ in 0..1000 {
        let obs: Vec<f32> = (0..cfg.obs_dim)
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        let got = policy.step(&obs, [0.0; 2]).expect("step");
        for actor in [&actor, &actor.clone().on(Backend::Candle)] {
            let want = actor.predict(&obs, 1);
            for (w, g) in want.iter().zip(&got.raw_action) {
                assert!((w - g).abs() < 1e-5);
            }
        }
    }
}
