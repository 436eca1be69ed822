//! What the Stage II tests share: a tiny Stage I controller to train on.
#![allow(dead_code)]

use phantom_train::controller::{Controller, Variant};
use phantom_train::nn::{Act, Net};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Writes `dir/controller.json`: a 2-D latent (LPC) or a 4-codeword codebook (VQ-LPC) over a
/// random 16-unit decoder, with a handful of expert actions as the OOD support.
pub fn write_controller(dir: &std::path::Path, variant: Variant) {
    let mut rng = Pcg64::seed_from_u64(5);
    std::fs::create_dir_all(dir).expect("mkdir");
    let d = 2;
    let c = Controller {
        variant,
        conditioned: false,
        latent_dim: d,
        codebook: if variant == Variant::VqLpc {
            vec![0.5, 0.0, 0.5, 0.5, 0.5, -0.5, 0.0, 0.0]
        } else {
            Vec::new()
        },
        decoder: Net::new(&[d, 16, 2], Act::Tanh, 1.0, &mut rng),
        action_scale: [1.0, 2.0],
        expert_actions: vec![
            [0.5, 0.0],
            [0.4, 0.5],
            [0.6, -0.5],
            [0.5, 0.1],
            [0.3, 0.0],
            [0.2, 1.0],
        ],
        ood_threshold: 0.3,
    };
    c.save(&dir.join("controller.json")).expect("save");
}
