//! `phantom-train perception-scans`: the labelled point plots of a recording (the
//! `nn_lidar_perception` layout, [`super::plots`]) as a labelled-scan file with its
//! train/validation split.
use std::path::PathBuf;

use clap::Parser;

use super::plots::{convert, read_labels, ConversionReport, PlotGeometry, SplitSettings};
use super::scan::write_jsonl;

/// `perception-scans`: point plots + labels → labelled scans (JSON Lines).
#[derive(Debug, Clone, Parser)]
pub struct PerceptionScansArgs {
    /// Folder of the plots (`image<step>.png`), e.g. `data/recorded_data/train1`.
    #[arg(long)]
    pub plots: PathBuf,
    /// Their labels CSV, e.g. `data/recorded_data/tags/Label_Data1.csv`.
    #[arg(long)]
    pub labels: PathBuf,
    /// The labelled-scan file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Prefix of the scan ids (default: the plots folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Consecutive scan numbers per split block.
    #[arg(long, default_value_t = SplitSettings::default().block_len)]
    pub block_len: u64,
    /// Share of blocks held out for validation.
    #[arg(long, default_value_t = SplitSettings::default().validation_share)]
    pub validation_share: f64,
    /// Seed of the split.
    #[arg(long, default_value_t = SplitSettings::default().seed)]
    pub split_seed: u64,
}

/// Converts and writes; prints what was converted and skipped.
pub fn run(args: &PerceptionScansArgs) -> anyhow::Result<ConversionReport> {
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.validation_share),
        "--validation-share must be in [0, 1], found {}",
        args.validation_share
    );
    let labels = read_labels(&args.labels)?;
    let name = args.name.clone().unwrap_or_else(|| {
        args.plots
            .file_name()
            .map_or_else(|| "scans".into(), |n| n.to_string_lossy().into_owned())
    });
    let split = SplitSettings {
        block_len: args.block_len,
        validation_share: args.validation_share,
        seed: args.split_seed,
    };
    let (scans, report) = convert(
        &args.plots,
        &labels,
        &name,
        &PlotGeometry::default(),
        &split,
    )?;
    write_jsonl(&args.out, &scans)?;
    println!(
        "{} scans ({} validation) → {}; skipped: {} labels without a corridor {:?}, {} labels \
         without a plot {:?}, {} plots without a label",
        report.scans,
        report.validation,
        args.out.display(),
        report.bad_labels.len(),
        report.bad_labels,
        report.missing_plots.len(),
        report.missing_plots,
        report.unlabelled_plots
    );
    Ok(report)
}
