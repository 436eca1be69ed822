//! `phantom-train perception` (`phantom train perception`): trains the row-geometry CNN
//! ([`super::cnn`]) on the real scans of the train split and artificial ones from the twin's
//! field ([`super::synthetic`]), each mirrored with probability ½ per epoch (y → −y: grid rows
//! flipped, heading and offset negated), and reports on the real validation split against the
//! line fit on the same grids: |heading error| and |offset error| (median, p90) and the
//! steering agreement of the correction each implies.
//!
//! Writes `row_geometry.onnx` (obs → heading rad, offset m, spacing m; the grid's contract in
//! its metadata), `row_cnn.json` (the network, to initialise a Stage II encoder) and
//! `perception_report.json` into `--out`.
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use phantom_core::grid::GridSettings;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::cnn::{RowCnn, RowCnnTape, TARGET_MEAN, TARGET_SCALE};
use super::heuristics::{fit_rows, occupied_cells, LineFitSettings};
use super::measure::{load_scans, summarize, MethodReport, Outcome};
use super::project::ScanProjector;
use super::scan::{LabelledScan, RowGeometry, Split};
use super::synthetic::{synthetic_scan, SyntheticSettings};
use crate::nn::{clip_grad_norm, Adam};

/// `perception`: the row-geometry CNN on real and artificial scans.
#[derive(Debug, Clone, Parser)]
pub struct PerceptionArgs {
    /// Labelled real scans (`perception-scans --out`): trains on `train`, reports on
    /// `validation`.
    #[arg(long)]
    pub scans: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "perception_cnn")]
    pub out: PathBuf,
    /// Artificial scans from the twin's field added to the training set.
    #[arg(long, default_value_t = 3000)]
    pub synthetic: usize,
    /// Epochs over the training set.
    #[arg(long, default_value_t = 12)]
    pub epochs: usize,
    /// Minibatch size.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Largest gradient norm.
    #[arg(long, default_value_t = 5.0)]
    pub max_grad_norm: f32,
    /// Seed (initialisation, artificial scans, order, mirroring).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// At most this many real training scans (0: all; a smoke run's budget).
    #[arg(long, default_value_t = 0)]
    pub limit_real: usize,
}

/// The result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PerceptionReport {
    /// Real scans trained on.
    pub real_train: usize,
    /// Artificial scans trained on.
    pub synthetic: usize,
    /// Real validation scans reported on.
    pub validation: usize,
    /// Mean training loss of each epoch.
    pub epoch_loss: Vec<f64>,
    /// On the validation split: the CNN, then the line fit.
    pub methods: Vec<MethodReport>,
}

/// A grid observation and its normalised targets.
struct Sample {
    obs: Vec<f32>,
    target: [f32; 3],
}

fn targets(g: &RowGeometry) -> [f32; 3] {
    let y = [g.heading_rad as f32, g.offset_m as f32, g.spacing_m as f32];
    std::array::from_fn(|k| (y[k] - TARGET_MEAN[k]) / TARGET_SCALE[k])
}

/// The grid flipped across the robot's x axis (row `iy` ↔ `cells_y − 1 − iy` in each band).
fn mirror_obs(obs: &[f32], nx: usize, ny: usize, out: &mut [f32]) {
    for (src, dst) in obs.chunks_exact(nx * ny).zip(out.chunks_exact_mut(nx * ny)) {
        for iy in 0..ny {
            dst[(ny - 1 - iy) * nx..(ny - iy) * nx].copy_from_slice(&src[iy * nx..(iy + 1) * nx]);
        }
    }
}

fn sample(p: &mut ScanProjector, s: &LabelledScan) -> anyhow::Result<Sample> {
    let mut obs = vec![0.0; p.obs_len()];
    p.project(s, &mut obs)?;
    Ok(Sample {
        obs,
        target: targets(&s.geometry()?),
    })
}

/// The row CNN's ONNX metadata: its role, the grid it reads (as the policy contract states a
/// grid) and its output.
fn onnx_metadata(grid: &GridSettings) -> Vec<(String, String)> {
    let bands = grid.height_bands_m.len();
    let (nx, ny) = (grid.cells_x, grid.cells_y);
    let geometry = crate::tasks::grid_geometry(grid);
    let frame = crate::tasks::grid_frame(grid);
    vec![
        ("phantom.role".to_string(), "row_geometry".to_string()),
        (
            "phantom.obs.layout".into(),
            format!("grid[{bands}x{nx}x{ny}]"),
        ),
        ("phantom.obs.units".into(), "grid:occupancy_0_1".into()),
        (
            "phantom.grid.resolution_m".into(),
            geometry.resolution_m.to_string(),
        ),
        (
            "phantom.grid.origin_m".into(),
            format!("{},{}", frame.origin_x_m, frame.origin_y_m),
        ),
        ("phantom.grid.height_bands_m".into(), frame.bands_text()),
        (
            "phantom.output".into(),
            "row_geometry[3]: heading_rad,offset_m,spacing_m".into(),
        ),
    ]
}

/// The real validation scans through the CNN and the line fit on the same grids, each scan
/// and its mirror: the labelled geometry and each method's outcome.
fn validate(
    net: &RowCnn,
    projector: &mut ScanProjector,
    val: &[&LabelledScan],
    grid: &GridSettings,
) -> anyhow::Result<(Vec<RowGeometry>, Vec<Outcome>, Vec<Outcome>)> {
    let fit = LineFitSettings::default();
    let (mut truth, mut cnn, mut line) = (Vec::new(), Vec::new(), Vec::new());
    let mut obs =
        vec![0.0f32; grid.cells_x as usize * grid.cells_y as usize * grid.height_bands_m.len()];
    for s in val {
        truth.push(s.geometry()?);
        let mut estimate =
            |scan: &LabelledScan| -> anyhow::Result<(RowGeometry, Option<RowGeometry>)> {
                projector.project(scan, &mut obs)?;
                let [h, o, sp] = RowCnn::geometry(&net.predict(&obs, 1));
                let g = RowGeometry {
                    heading_rad: h,
                    offset_m: o,
                    spacing_m: sp,
                };
                Ok((g, fit_rows(&occupied_cells(&obs, grid), &fit)))
            };
        let (c, l) = estimate(s)?;
        let (cm, lm) = estimate(&s.mirrored())?;
        cnn.push(Outcome {
            steer: Some(c.correction_rad()),
            mirrored: Some(cm.correction_rad()),
            rows: Some(c),
        });
        line.push(Outcome {
            steer: l.map(|g| g.correction_rad()),
            mirrored: lm.map(|g| g.correction_rad()),
            rows: l,
        });
    }
    Ok((truth, cnn, line))
}

/// Trains, reports and writes the model.
pub fn run(args: &PerceptionArgs) -> anyhow::Result<PerceptionReport> {
    println!("perception args: {args:?}");
    anyhow::ensure!(
        args.batch > 0 && args.epochs > 0,
        "--batch and --epochs must be ≥ 1"
    );
    let scans = load_scans(&args.scans)?;
    let grid = crate::tasks::training_grid();
    let (nx, ny, bands) = (
        grid.cells_x as usize,
        grid.cells_y as usize,
        grid.height_bands_m.len(),
    );
    let mut projector = ScanProjector::new(grid.clone())?;
    let mut rng = Pcg64::seed_from_u64(args.seed);
    let mut train: Vec<Sample> = Vec::new();
    let mut val: Vec<&LabelledScan> = Vec::new();
    for s in &scans {
        match s.split {
            Split::Train if args.limit_real == 0 || train.len() < args.limit_real => {
                train.push(sample(&mut projector, s)?)
            }
            Split::Validation => val.push(s),
            Split::Train => {}
        }
    }
    let real_train = train.len();
    anyhow::ensure!(
        real_train > 0 && !val.is_empty(),
        "{}: needs train and validation scans",
        args.scans.display()
    );
    let synth = SyntheticSettings::default();
    for k in 0..args.synthetic {
        let s = synthetic_scan(format!("synthetic/{k}"), &synth, &mut rng)?;
        train.push(sample(&mut projector, &s)?);
    }
    println!(
        "training on {real_train} real + {} artificial scans, reporting on {} real validation scans",
        args.synthetic,
        val.len()
    );
    let mut net = RowCnn::new([bands, ny, nx], &mut rng)?;
    let (mut opt_t, mut opt_h) = (
        Adam::new(net.trunk.params.len(), args.lr),
        Adam::new(net.head.params.len(), args.lr),
    );
    let d = nx * ny * bands;
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut epoch_loss = Vec::new();
    let bar = indicatif::ProgressBar::new((args.epochs * train.len().div_ceil(args.batch)) as u64);
    let mut x = Vec::with_capacity(args.batch * d);
    let mut t = Vec::with_capacity(args.batch * 3);
    let mut flipped = vec![0.0f32; d];
    for epoch in 0..args.epochs {
        order.shuffle(&mut rng);
        let mut total = 0.0f64;
        for chunk in order.chunks(args.batch) {
            x.clear();
            t.clear();
            for &i in chunk {
                let s = &train[i];
                if rng.random::<bool>() {
                    mirror_obs(&s.obs, nx, ny, &mut flipped);
                    x.extend_from_slice(&flipped);
                    t.extend_from_slice(&[-s.target[0], -s.target[1], s.target[2]]);
                } else {
                    x.extend_from_slice(&s.obs);
                    t.extend_from_slice(&s.target);
                }
            }
            let b = chunk.len();
            let mut tape = RowCnnTape::default();
            let y = net.forward(&x, b, &mut tape);
            // L = mean over the batch of Σ_k (y − t)²; dL/dy = 2 (y − t) / b.
            let mut dy = vec![0.0f32; y.len()];
            for ((g, yv), tv) in dy.iter_mut().zip(&y).zip(&t) {
                let e = yv - tv;
                total += f64::from(e * e);
                *g = 2.0 * e / b as f32;
            }
            let mut gt = vec![0.0f32; net.trunk.params.len()];
            let mut gh = vec![0.0f32; net.head.params.len()];
            net.backward(&tape, &dy, &mut gt, &mut gh);
            clip_grad_norm(&mut [&mut gt, &mut gh], args.max_grad_norm);
            opt_t.step(&mut net.trunk.params, &gt, 1e-8);
            opt_h.step(&mut net.head.params, &gh, 1e-8);
            bar.inc(1);
        }
        let mean = total / train.len() as f64;
        bar.println(format!("losses/epoch {epoch}: {mean:.4}"));
        epoch_loss.push(mean);
    }
    bar.finish_and_clear();

    let (truth, cnn, line) = validate(&net, &mut projector, &val, &grid)?;
    let report = PerceptionReport {
        real_train,
        synthetic: args.synthetic,
        validation: val.len(),
        epoch_loss,
        methods: vec![
            summarize("row CNN (its correction)", "rad", &truth, &cnn),
            summarize("line fit (its correction)", "rad", &truth, &line),
        ],
    };
    let table = super::measure::PerceptionEvalReport {
        scans: val.len(),
        source: format!("{} (validation split)", args.scans.display()),
        model: args.out.display().to_string(),
        methods: report.methods.clone(),
    }
    .table();
    println!("{table}");

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let metadata = onnx_metadata(&grid);
    let onnx = args.out.join("row_geometry.onnx");
    std::fs::write(&onnx, net.to_onnx(&metadata))
        .with_context(|| format!("writing {}", onnx.display()))?;
    std::fs::write(args.out.join("row_cnn.json"), serde_json::to_string(&net)?)?;
    std::fs::write(
        args.out.join("perception_report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    println!("wrote {}", onnx.display());
    Ok(report)
}
