//! What the Stage II benches share.
use phantom_train::controller::{Controller, Variant};
use phantom_train::nn::{Act, Net};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// A Stage I controller of the bundled size (4-d latent, decoder `[4, 128, 128, 2]`) with
/// random weights, in `dir`: a run's time does not depend on what the decoder learned.
pub fn write_controller(dir: &std::path::Path) {
    let mut rng = Pcg64::seed_from_u64(5);
    std::fs::create_dir_all(dir).expect("mkdir");
    let c = Controller {
        variant: Variant::Lpc,
        conditioned: false,
        latent_dim: 4,
        codebook: Vec::new(),
        decoder: Net::new(&[4, 128, 128, 2], Act::Tanh, 1.0, &mut rng),
        action_scale: [1.2, 3.0],
        expert_actions: vec![[0.5, 0.0], [0.4, 0.5], [0.6, -0.5], [0.9, 0.1]],
        ood_threshold: 0.3,
    };
    c.save(&dir.join("controller.json")).expect("save");
}

/// `phantom train stage2` on `task` with the Stage I controller in `ctrl`, writing to `out`,
/// for `steps` environment steps at seed 1, with `extra` flags after those.
pub fn stage2_args(
    task: &str,
    ctrl: &str,
    out: &std::path::Path,
    steps: usize,
    extra: &[&str],
) -> phantom_train::ppo::Stage2Args {
    use clap::Parser;
    let steps = steps.to_string();
    let mut argv = vec![
        "stage2",
        "--task",
        task,
        "--controller",
        ctrl,
        "--out",
        out.to_str().unwrap_or_default(),
        "--total-timesteps",
        &steps,
        "--seed",
        "1",
    ];
    argv.extend_from_slice(extra);
    phantom_train::ppo::Stage2Args::parse_from(argv)
}
