//! `phantom sim`: expert demonstrations in the twin, written as demonstration bags.
use std::path::PathBuf;

use anyhow::{anyhow, bail, Context as _, Result};
use clap::Args;
use phantom_bag::{BagWriter, WriterSettings};
use phantom_core::expert::{NmpcExpertParams, RowChangeSettings, TurnDirection};
use phantom_core::twin::{Twin, TwinParams};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::sim::episode::{self, EpisodeEnd, ExpertSpec};
use crate::sim::{record, scenario};
use phantom::install_layout;
use phantom::params;
use phantom::ros_args::RosArgs;

/// Arguments of `phantom sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Which expert drives: `nmpc` or `row_change`.
    #[arg(long)]
    pub expert: String,
    /// NMPC configuration from the params file (default: every configuration in turn).
    #[arg(long)]
    pub config: Option<String>,
    /// Episodes to run.
    #[arg(long, default_value_t = 4)]
    pub episodes: usize,
    /// Seed of the scenarios (routes, spawn poses, row-change directions).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output bag.
    #[arg(long)]
    pub out: PathBuf,
    /// NMPC params file (ROS 2 layout, `nmpc_expert:`).
    #[arg(long, default_value = "params/nmpc_expert.yaml")]
    pub nmpc_params: String,
    /// Twin params file (ROS 2 layout, `twin:`).
    #[arg(long, default_value = "params/twin.yaml")]
    pub twin_params: String,
    /// The NMPC predicts with the twin's effects and is bounded by its limits, as
    /// `model_from_twin: true` in the NMPC params: the expert of a twin calibrated by `phantom
    /// sysid`, whose demonstrations then suit that robot.
    #[arg(long, default_value_t = false)]
    pub model_from_twin: bool,
    /// Time limit per episode, s.
    #[arg(long, default_value_t = 90.0)]
    pub max_episode_s: f64,
}

fn load<T: serde::de::DeserializeOwned>(node: &str, file: &str) -> Result<T> {
    let path = install_layout::resolve(file, "params")
        .ok_or_else(|| anyhow!("params file {file} not found"))?;
    let args = RosArgs {
        params_files: vec![path],
        ..RosArgs::default()
    };
    Ok(params::load(node, &args)?)
}

/// Runs `phantom sim`.
pub fn run(a: SimArgs) -> Result<()> {
    let twin_params: TwinParams = load("twin", &a.twin_params)?;
    let mut twin = Twin::new(&twin_params).map_err(|e| anyhow!("twin params: {e}"))?;
    let specs: Vec<Box<dyn Fn(&mut Pcg64Mcg, &phantom_core::twin::TwinState) -> ExpertSpec>> =
        match a.expert.as_str() {
            "nmpc" => {
                let mut p: NmpcExpertParams = load("nmpc_expert", &a.nmpc_params)?;
                p.model_from_twin |= a.model_from_twin;
                p.apply_twin(&twin_params);
                p.validate().map_err(|e| anyhow!("nmpc params: {e}"))?;
                let names: Vec<String> = match &a.config {
                    Some(c) if p.configs.contains_key(c) => vec![c.clone()],
                    Some(c) => bail!(
                        "no NMPC configuration `{c}` (have {:?})",
                        p.configs.keys().collect::<Vec<_>>()
                    ),
                    None => p.configs.keys().cloned().collect(),
                };
                names
                    .into_iter()
                    .map(|name| {
                        let settings = p.configs[&name].clone();
                        Box::new(
                            move |rng: &mut Pcg64Mcg, start: &phantom_core::twin::TwinState| {
                                ExpertSpec::Nmpc {
                                    config: name.clone(),
                                    settings: Box::new(settings.clone()),
                                    waypoints: scenario::route(
                                        &scenario::RouteScenario::default(),
                                        start,
                                        rng,
                                    ),
                                }
                            },
                        )
                            as Box<
                                dyn Fn(&mut Pcg64Mcg, &phantom_core::twin::TwinState) -> ExpertSpec,
                            >
                    })
                    .collect()
            }
            "row_change" => vec![Box::new(
                |rng: &mut Pcg64Mcg, _: &phantom_core::twin::TwinState| ExpertSpec::RowChange {
                    settings: RowChangeSettings {
                        direction: if rng.random_bool(0.5) {
                            TurnDirection::Left
                        } else {
                            TurnDirection::Right
                        },
                        rows_to_skip: rng.random_range(0..2),
                        ..RowChangeSettings::default()
                    },
                },
            )],
            other => bail!("unknown expert `{other}` (nmpc | row_change)"),
        };
    let mut writer = BagWriter::create(&a.out, WriterSettings::default())
        .with_context(|| format!("creating {}", a.out.display()))?;
    record::add_topics(&mut writer)?;
    let mut t_ns: u64 = 1_700_000_000_000_000_000;
    let (mut done, mut steps) = (0usize, 0usize);
    for k in 0..a.episodes {
        // Each episode has its own stream, so episode k is the same whatever came before it.
        let mut rng =
            Pcg64Mcg::seed_from_u64(a.seed.wrapping_mul(1_000_003).wrapping_add(k as u64));
        let start = scenario::spawn(&mut rng);
        let spec = specs[k % specs.len()](&mut rng, &start);
        let ep = episode::run(&spec, &mut twin, start, a.max_episode_s)
            .map_err(|e| anyhow!("episode {k}: {e}"))?;
        done += usize::from(ep.end == EpisodeEnd::Done);
        steps += ep.samples.len();
        let end = record::write_episode(&mut writer, &spec, a.seed, k, &ep, t_ns)?;
        eprintln!(
            "episode {k}: {} {} — {:?} after {:.1} s",
            spec.kind(),
            spec.config(),
            ep.end,
            ep.samples.len() as f64 * 0.02
        );
        t_ns = end + 1_000_000_000;
    }
    let report = writer.finish()?;
    println!(
        "{}: {} episodes ({done} done), {:.1} s of driving, {} messages",
        a.out.display(),
        a.episodes,
        steps as f64 * 0.02,
        report.message_count
    );
    Ok(())
}
