//! The symmetric export (issue 26, item 4; `perception::symmetric_export`) gives the mirrored
//! command for the mirrored grid, |ω(g) + ω(mirror g)| p95 ≤ 0.05 rad/s, on twin observations
//! (the grid flipped) and on the real fixture scans (the scan's points mirrored, then projected
//! as the node projects a cloud, which is not exactly a flip where points sit on cell edges): a
//! Phantom and a VQ-Phantom on the bundled under-canopy decoders (read back from
//! `models/under_canopy*/decoder.onnx`), their backbone and heads seeded at random so that
//! nothing but the construction makes them symmetric. The grid-from-scratch LPC-Occupancy
//! (`models/under_canopy`) is measured the same way and fails it, so the measure can fail.
use std::path::{Path, PathBuf};

use phantom_policy::{read_contract, Policy, Task};
use phantom_train::perception::cnn::RowCnn;
use phantom_train::perception::decoder_import::from_model_dir;
use phantom_train::perception::measure::measure;
use phantom_train::perception::plots::{convert, read_labels, PlotGeometry, SplitSettings};
use phantom_train::perception::stage2_encoder::{BackboneMode, Stage2Backbone};
use phantom_train::perception::symmetric_export;
use phantom_train::perception::LabelledScan;
use phantom_train::tasks::{training_grid, VecEnv};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// The bound on |ω(g) + ω(mirror g)|, rad/s.
const GOAL_P95_RAD_S: f64 = 0.05;

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

fn real_scans() -> Vec<LabelledScan> {
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/perception/nn_lidar_perception");
    let labels = read_labels(&fixture.join("tags/Label_Data1.csv")).expect("labels");
    convert(
        &fixture.join("train1"),
        &labels,
        "train1",
        &PlotGeometry::default(),
        &SplitSettings::default(),
    )
    .expect("converts")
    .0
}

/// Twin grids: 8 environments driven straight for 30 steps (spawned turned and offset, so the
/// rows cross the grid at many angles), every 3rd observation.
fn twin_grids() -> Vec<Vec<f32>> {
    let mut envs = VecEnv::new(Task::UNDER_CANOPY, 8, 26, |_| {});
    let d = envs.obs_dim;
    let mut out = Vec::new();
    for step in 0..30 {
        if step % 3 == 0 {
            out.extend(envs.obs.chunks_exact(d).map(<[f32]>::to_vec));
        }
        envs.step(&[[0.5, 0.0]; 8]);
    }
    out
}

fn flip(g: &[f32]) -> Vec<f32> {
    let grid = training_grid();
    let (nx, ny) = (grid.cells_x as usize, grid.cells_y as usize);
    let mut m = g.to_vec();
    for (s, d) in g.chunks_exact(nx * ny).zip(m.chunks_exact_mut(nx * ny)) {
        for iy in 0..ny {
            d[(ny - 1 - iy) * nx..(ny - iy) * nx].copy_from_slice(&s[iy * nx..(iy + 1) * nx]);
        }
    }
    m
}

fn p95(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[((xs.len() as f64 * 0.95).ceil() as usize).saturating_sub(1)]
}

/// p95 of |ω(g) + ω(mirror g)| of `dir`'s policy over twin grids, and the share that turn.
fn twin_mirror_p95(dir: &Path, grids: &[Vec<f32>]) -> (f64, f64) {
    let c = read_contract(&dir.join("encoder.onnx")).expect("contract");
    let config = phantom_train::eval::probe_config(Task::UNDER_CANOPY, c.variant, c.conditioned);
    let mut policy = Policy::load(
        &dir.join("encoder.onnx"),
        &dir.join("decoder.onnx"),
        &config,
    )
    .expect("loads as the node loads it");
    let (mut errs, mut turning) = (Vec::new(), 0usize);
    for g in grids {
        let a = policy.step(g, [0.0; 2]).expect("step");
        let m = policy.step(&flip(g), [0.0; 2]).expect("step");
        errs.push(f64::from((a.omega_rad_s + m.omega_rad_s).abs()));
        turning += usize::from(a.omega_rad_s.abs() > 0.05);
    }
    (p95(errs), turning as f64 / grids.len() as f64)
}

/// A Phantom on `decoder_dir`'s decoder with a seeded random backbone and head, exported into
/// `out`; returns the largest |ω(g) + ω(mirror g)| of the unsymmetrised policy over `grids`.
fn random_phantom(decoder_dir: &str, mode: BackboneMode, out: &Path, grids: &[Vec<f32>]) -> f32 {
    let c = from_model_dir(&model(decoder_dir)).expect("the bundled decoder reads back");
    let mut rng = Pcg64::seed_from_u64(26);
    let grid = training_grid();
    let input = [
        grid.height_bands_m.len(),
        grid.cells_y as usize,
        grid.cells_x as usize,
    ];
    let b = Stage2Backbone::new(RowCnn::new(input, &mut rng).expect("fits"), mode).expect("ok");
    let out_dim = if c.codebook.is_empty() {
        c.latent_dim
    } else {
        c.codebook_size()
    };
    // A large last gain: a head near zero would command the same turn everywhere.
    let actor = b.network(64, out_dim, 4.0, &mut rng);
    symmetric_export::write(&b, &actor, &c, Task::UNDER_CANOPY, None, out).expect("export");
    let support = std::fs::read(model(decoder_dir).join("ood_support.json")).expect("support");
    std::fs::write(out.join("ood_support.json"), support).expect("support");
    let omega = |g: &[f32]| {
        let y = actor.predict(&b.features(g, 1), 1);
        let raw = if c.codebook.is_empty() {
            c.decode(&y, [0.0; 2])
        } else {
            let k = (0..y.len()).fold(0, |k, j| if y[j] > y[k] { j } else { k });
            c.decode_code(k, [0.0; 2])
        };
        raw[1] * c.action_scale[1]
    };
    grids
        .iter()
        .map(|g| (omega(g) + omega(&flip(g))).abs())
        .fold(0.0, f32::max)
}

#[test]
fn a_symmetric_phantom_commands_the_mirrored_turn_on_twin_and_real_scans() {
    let grids = twin_grids();
    let scans = real_scans();
    let tmp = tempfile::tempdir().expect("tmp");
    for (decoder, mode) in [
        ("under_canopy", BackboneMode::Frozen),
        ("under_canopy", BackboneMode::FineTune),
        ("under_canopy_vq", BackboneMode::Frozen),
    ] {
        let dir = tmp.path().join(format!("{decoder}_{mode:?}"));
        std::fs::create_dir_all(&dir).expect("dir");
        let raw = random_phantom(decoder, mode, &dir, &grids);
        let (twin, _) = twin_mirror_p95(&dir, &grids);
        assert!(
            twin <= GOAL_P95_RAD_S,
            "{decoder} {mode:?}: twin mirror error p95 {twin} rad/s"
        );
        // The unsymmetrised policy is not symmetric: the export's symmetry is the construction's.
        assert!(
            raw > 0.05,
            "{decoder} {mode:?}: the unsymmetrised policy is symmetric already ({raw})"
        );
        let real = measure(&scans, &dir, "fixture").expect("measure");
        let p = real.methods[0].mirror_error[1];
        assert!(
            p <= GOAL_P95_RAD_S,
            "{decoder} {mode:?}: real-scan mirror error p95 {p} rad/s"
        );
    }
    // LPC-Occupancy, an MLP on the grid, is symmetric only as far as training made it.
    let (occupancy, _) = twin_mirror_p95(&model("under_canopy"), &grids);
    assert!(
        occupancy > GOAL_P95_RAD_S,
        "the grid model's p95 {occupancy} passes too: the measure cannot tell"
    );
}
