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
    /// Twin params files (ROS 2 layout, `twin:`): episode k drives robot k mod their number,
    /// e.g. the robots `phantom train twins` draws from a task params file's randomization, so
    /// the demonstrations span the robots Stage II trains on.
    #[arg(long, num_args = 1.., default_value = "params/twin.yaml")]
    pub twin_params: Vec<String>,
    /// The NMPC predicts with the twin's effects and is bounded by its limits, as
    /// `model_from_twin: true` in the NMPC params: the expert of a twin calibrated by `phantom
    /// sysid`, whose demonstrations then suit that robot; with several `--twin-params`, each
    /// episode's expert predicts with the robot it drives.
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

/// Which expert drives, with what it reads.
enum Expert {
    /// The NMPC with its params file and the configurations taken in turn.
    Nmpc {
        params: Box<NmpcExpertParams>,
        configs: Vec<String>,
    },
    RowChange,
}

impl Expert {
    fn from_args(a: &SimArgs) -> Result<Self> {
        match a.expert.as_str() {
            "nmpc" => {
                let mut params: NmpcExpertParams = load("nmpc_expert", &a.nmpc_params)?;
                params.model_from_twin |= a.model_from_twin;
                let configs = match &a.config {
                    Some(c) if params.configs.contains_key(c) => vec![c.clone()],
                    Some(c) => bail!(
                        "no NMPC configuration `{c}` (have {:?})",
                        params.configs.keys().collect::<Vec<_>>()
                    ),
                    None => params.configs.keys().cloned().collect(),
                };
                Ok(Self::Nmpc {
                    params: Box::new(params),
                    configs,
                })
            }
            "row_change" => Ok(Self::RowChange),
            other => bail!("unknown expert `{other}` (nmpc | row_change)"),
        }
    }

    /// Episode `k`'s expert on `robot`, starting at `start`: the NMPC's k-th configuration in
    /// turn with a random route, or a row change in a random direction.
    fn spec(
        &self,
        k: usize,
        robot: &TwinParams,
        rng: &mut Pcg64Mcg,
        start: &phantom_core::twin::TwinState,
    ) -> Result<ExpertSpec> {
        Ok(match self {
            Self::Nmpc { params, configs } => {
                let mut p = params.as_ref().clone();
                p.apply_twin(robot);
                p.validate().map_err(|e| anyhow!("nmpc params: {e}"))?;
                let name = &configs[k % configs.len()];
                ExpertSpec::Nmpc {
                    config: name.clone(),
                    settings: Box::new(p.configs[name].clone()),
                    waypoints: scenario::route(&scenario::RouteScenario::default(), start, rng),
                }
            }
            Self::RowChange => ExpertSpec::RowChange {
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
        })
    }
}

/// Runs `phantom sim`.
pub fn run(a: SimArgs) -> Result<()> {
    if a.twin_params.is_empty() {
        bail!("--twin-params needs at least one file");
    }
    let robots = a
        .twin_params
        .iter()
        .map(|f| load::<TwinParams>("twin", f).with_context(|| format!("twin params {f}")))
        .collect::<Result<Vec<_>>>()?;
    for (p, f) in robots.iter().zip(&a.twin_params) {
        Twin::new(p).map_err(|e| anyhow!("twin params {f}: {e}"))?;
    }
    let expert = Expert::from_args(&a)?;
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
        let robot = k % robots.len();
        let spec = expert.spec(k, &robots[robot], &mut rng, &start)?;
        // A new twin each episode: the effects hold state (a lag's output, a delay's queue)
        // that would otherwise carry the last episode's end into this one's start.
        let mut twin = Twin::new(&robots[robot]).map_err(|e| anyhow!("twin params: {e}"))?;
        let ep = episode::run(&spec, &mut twin, start, a.max_episode_s)
            .map_err(|e| anyhow!("episode {k}: {e}"))?;
        done += usize::from(ep.end == EpisodeEnd::Done);
        steps += ep.samples.len();
        let end = record::write_episode(&mut writer, &spec, a.seed, k, &ep, t_ns)?;
        eprintln!(
            "episode {k}: {} {} on {} — {:?} after {:.1} s",
            spec.kind(),
            spec.config(),
            a.twin_params[robot],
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A bag's messages: topic, log time, bytes (the file also holds the writer's metadata).
    fn sim(dir: &std::path::Path, name: &str, twins: &[String]) -> Vec<(String, u64, Vec<u8>)> {
        let out = dir.join(name);
        run(SimArgs {
            expert: "row_change".into(),
            config: None,
            episodes: 2,
            seed: 2,
            out: out.clone(),
            nmpc_params: "params/nmpc_expert.yaml".into(),
            twin_params: twins.to_vec(),
            model_from_twin: false,
            max_episode_s: 30.0,
        })
        .expect("sim");
        phantom_bag::BagReader::open(&out)
            .expect("bag")
            .messages(phantom_bag::Filter::all())
            .expect("messages")
            .map(|m| {
                let m = m.expect("message");
                (m.topic().to_string(), m.log_time, m.data().to_vec())
            })
            .collect()
    }

    /// Episode k drives robot k mod n, each episode on a new twin: the same robot twice records
    /// what one robot does, and another second robot changes what is recorded.
    #[test]
    fn episodes_take_the_robots_in_turn() {
        let dir = tempfile::tempdir().expect("tempdir");
        let default = concat!(env!("CARGO_MANIFEST_DIR"), "/../params/twin.yaml").to_string();
        let slow = dir.path().join("slow_turning.yaml");
        std::fs::write(
            &slow,
            "twin:\n  ros__parameters:\n    omega_gain:\n      gain: 0.3\n",
        )
        .expect("write");
        let slow = slow.display().to_string();
        let one = sim(dir.path(), "one.mcap", std::slice::from_ref(&default));
        let twice = sim(
            dir.path(),
            "twice.mcap",
            &[default.clone(), default.clone()],
        );
        let mixed = sim(dir.path(), "mixed.mcap", &[default.clone(), slow]);
        assert_eq!(one, twice, "the same robot twice is one robot");
        assert_ne!(
            one, mixed,
            "the second episode drove the slow-turning robot"
        );
        let e = run(SimArgs {
            twin_params: vec![dir.path().join("missing.yaml").display().to_string()],
            ..SimArgs {
                expert: "row_change".into(),
                config: None,
                episodes: 1,
                seed: 0,
                out: dir.path().join("never.mcap"),
                nmpc_params: "params/nmpc_expert.yaml".into(),
                twin_params: Vec::new(),
                model_from_twin: false,
                max_episode_s: 1.0,
            }
        })
        .expect_err("a missing twin file");
        assert!(format!("{e:#}").contains("missing.yaml"), "{e:#}");
    }
}
