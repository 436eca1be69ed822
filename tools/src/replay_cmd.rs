//! `phantom replay BAG --node under_canopy --out OUT.mcap [--report DIR]`: a recorded run
//! through the live node's pipeline, on bag time, as fast as the CPU allows. Every node
//! replays: the ones that drive (`under_canopy`, `row_change`, `field`, `waypoint`,
//! `nmpc_expert`: their commands), the `twin` (its odometry and IMU, [`crate::replay::twin`])
//! and the `record`er (its bag from the same inputs, [`crate::replay::record`]).
use std::path::PathBuf;

use crate::replay::engine::{self, ReplaySettings, ReplayTopics};
use crate::replay::plots;
use crate::replay::report::{Report, ReportSettings, Timing};
use anyhow::{anyhow, Context, Result};
use clap::Args;
use phantom::field_node::{configure_field, pipeline_of};
use phantom::grid_policy_node::configure;
use phantom::node_common::load_policy;
use phantom::ros_args::RosArgs;
use phantom::{nmpc_expert_node, waypoint_node};
use phantom_bag::{ChunkCompression, WriterSettings};
use phantom_core::safety::SafetySettings;
use phantom_pipelines::grid_policy::GridPolicyPipeline;
use phantom_pipelines::NodePipeline;
use phantom_policy::Task;

use crate::node_choice::{NodeChoice, Spelling};
use phantom_policy::NodeKind;

/// The grid-policy node of `task` (`under_canopy`, `row_change`), the nodes `phantom demo`
/// drives; a task of another node is refused (the waypoint task's demonstrations are
/// `phantom sim`'s).
pub(crate) fn grid_policy_node(task: Task) -> Result<&'static str> {
    match task.spec().node {
        NodeKind::GridPolicy => Ok(task.as_str()),
        NodeKind::WaypointPolicy => Err(anyhow!(
            "demo runs the grid tasks' nodes and the field node; the {task} task has no demo"
        )),
    }
}

/// The nodes a replay may run: every task's, the NMPC expert, the field node, the twin and
/// the recorder.
fn replay_nodes() -> impl clap::builder::TypedValueParser<Value = NodeChoice> {
    NodeChoice::value_parser(
        NodeChoice::tasks_and(&[
            NodeChoice::NmpcExpert,
            NodeChoice::Field,
            NodeChoice::Twin,
            NodeChoice::Record,
        ]),
        Spelling::Cli,
    )
}

/// Replays a bag through a node's pipeline with the bag's time as the clock, and writes a bag
/// with the inputs plus the replayed outputs (/phantom/replay/{cmd_vel,grid,diagnostics,status}).
///
/// Ticks: at the recorded node's own tick times (`t_ns` of /phantom/status) when the bag has
/// them, else at the recorded /cmd_vel times, else every control period from the first input.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP bag to replay.
    pub bag: PathBuf,
    /// Node whose pipeline runs: a task's, the NMPC expert, the field node, the twin or the
    /// recorder (the node's own params, as `--params` gives them).
    #[arg(long, value_parser = replay_nodes(), required_unless_present = "publish")]
    pub node: Option<NodeChoice>,
    /// ROS 2 params file, as the node takes with `--params-file` (section `<node>:`).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Model folder (encoder.onnx + decoder.onnx); overrides the params' `model_dir`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output bag.
    #[arg(long, required_unless_present = "publish")]
    pub out: Option<PathBuf>,
    /// Republish the bag on ROS 2 instead (like `ros2 bag play`), with `/clock`.
    #[arg(long)]
    pub publish: bool,
    /// With --publish: playback rate (1 = real time).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// With --publish: start over at the end until interrupted.
    #[arg(long = "loop")]
    pub looped: bool,
    /// With --publish: ROS arguments (`-r`, `__node:=`), as a node takes them.
    #[arg(last = true)]
    pub ros_args: Vec<String>,
    /// Write report.json, timing.json, PNGs and report.html into this folder.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Tick every control period from the first input even when recorded tick times exist.
    #[arg(long)]
    pub fixed_rate: bool,
    /// Length of the report's agreement segments, s.
    #[arg(long, default_value_t = 10.0)]
    pub segment_s: f64,
    /// zstd-compress the output bag's chunks (smaller file; about 5× slower on cloud data,
    /// whose float noise barely compresses).
    #[arg(long)]
    pub compress: bool,
    /// Recorded command topic to compare with.
    #[arg(long, default_value = "/cmd_vel")]
    pub recorded_cmd: String,
}

use crate::replay::publish as crate_publish;

impl ReplayArgs {
    /// The replay `phantom demo` runs on its own recording.
    pub fn for_demo(
        bag: PathBuf,
        params: Option<PathBuf>,
        model: Option<PathBuf>,
        out: PathBuf,
        report: PathBuf,
        node: NodeChoice,
    ) -> Self {
        Self {
            bag,
            node: Some(node),
            params,
            model,
            out: Some(out),
            report: Some(report),
            fixed_rate: false,
            segment_s: 10.0,
            compress: false,
            recorded_cmd: "/cmd_vel".into(),
            publish: false,
            rate: 1.0,
            looped: false,
            ros_args: Vec::new(),
        }
    }
}

/// How a node's replay writes its outputs and compares: its settings, from the arguments.
struct Output<'a> {
    a: &'a ReplayArgs,
    out: &'a std::path::Path,
}

impl Output<'_> {
    /// Replays the bag through `pipeline`, the node `node` configured with `safety`, its
    /// command stamped or not and in `frame`, writing the grid or not.
    fn replay<P: NodePipeline>(
        &self,
        pipeline: &mut P,
        node: &'static str,
        safety: &SafetySettings,
        (stamped, frame, grid): (bool, &str, bool),
    ) -> Result<Replayed> {
        let a = self.a;
        let settings = ReplaySettings {
            node: node.to_owned(),
            topics: ReplayTopics {
                recorded_cmd: a.recorded_cmd.clone(),
                ..ReplayTopics::default()
            },
            safety: safety.clone(),
            stamped_cmd_vel: stamped,
            base_frame: frame.to_owned(),
            write_grid: grid,
            force_fixed_rate: a.fixed_rate,
            writer: WriterSettings {
                compression: if a.compress {
                    ChunkCompression::Zstd
                } else {
                    ChunkCompression::None
                },
                ..WriterSettings::default()
            },
        };
        let outcome = engine::replay(pipeline, &a.bag, self.out, &settings)
            .with_context(|| format!("replaying {}", a.bag.display()))?;
        Ok((node, safety.clone(), outcome))
    }
}

/// The node replayed, its safety settings (the report's limits) and what the replay gave.
type Replayed = (&'static str, SafetySettings, engine::ReplayOutcome);

/// Sets up `kind`'s pipeline as the node does from `ros_args` (and `--model`) and replays.
fn replay_node(kind: NodeChoice, ros_args: &RosArgs, o: &Output<'_>) -> Result<Replayed> {
    let model = o.a.model.as_ref().map(|m| m.display().to_string());
    match kind {
        NodeChoice::Field => {
            if model.is_some() {
                return Err(anyhow!(
                    "--model: the field node has two models; set under_canopy_model_dir and \
                     row_change_model_dir in --params"
                ));
            }
            let c = configure_field("field", ros_args)?;
            let p = &c.params;
            let shape = (p.stamped_cmd_vel, p.base_frame.as_str(), p.publish_grid);
            o.replay(&mut pipeline_of(&c)?, "field", &p.safety, shape)
        }
        NodeChoice::Task(task) => match task.spec().node {
            NodeKind::GridPolicy => {
                let node = task.as_str();
                let configured = configure(task, node, ros_args, model.as_deref())?;
                let p = configured.params;
                let settings = p.pipeline_settings();
                let (policy, _) = load_policy(
                    &configured.model_dir.display().to_string(),
                    &settings.policy_config(task)?,
                )?;
                let mut pipeline = GridPolicyPipeline::new(&settings, task, policy)?;
                let shape = (p.stamped_cmd_vel, p.base_frame.as_str(), p.publish_grid);
                o.replay(&mut pipeline, node, &p.safety, shape)
            }
            NodeKind::WaypointPolicy => {
                let mut ros_args = ros_args.clone();
                if let Some(m) = model {
                    ros_args.params.push(("model_dir".into(), m));
                }
                let (p, _) = waypoint_node::configure(&ros_args)?;
                let mut pipeline = waypoint_node::pipeline_of(&p)?;
                let shape = (p.stamped_cmd_vel, p.base_frame.as_str(), false);
                o.replay(&mut pipeline, task.as_str(), &p.safety, shape)
            }
        },
        NodeChoice::NmpcExpert => {
            if model.is_some() {
                return Err(anyhow!(
                    "--model: the NMPC expert has no model; its configuration is in --params"
                ));
            }
            let (p, name) = nmpc_expert_node::configure(ros_args)?;
            let mut pipeline = nmpc_expert_node::pipeline_of(&p, &name)?;
            let shape = (p.stamped_cmd_vel, p.base_frame.as_str(), false);
            o.replay(&mut pipeline, "nmpc_expert", &p.safety, shape)
        }
        NodeChoice::Twin | NodeChoice::Record => Err(anyhow!(
            "{kind:?} replays through its own runner, not a driving node's"
        )),
    }
}

/// Runs `phantom replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    if a.publish {
        let settings = crate_publish::PublishSettings {
            rate: a.rate,
            looped: a.looped,
        };
        return crate_publish::run(&a.bag, &settings, a.ros_args.clone());
    }
    let (Some(node_kind), Some(out)) = (a.node, a.out.clone()) else {
        return Err(anyhow!("--node and --out are needed (or --publish)"));
    };
    if out == a.bag {
        return Err(anyhow!("--out is the input bag"));
    }
    let ros_args = RosArgs {
        params_files: a.params.iter().cloned().collect(),
        ..RosArgs::default()
    };
    match node_kind {
        NodeChoice::Twin => return crate::replay::twin::run(&a, &ros_args, &out),
        NodeChoice::Record => return crate::replay::record::run(&a, &ros_args, &out),
        _ => {}
    }
    let output = Output { a: &a, out: &out };
    let (node, safety, outcome) = replay_node(node_kind, &ros_args, &output)?;
    for d in &outcome.damage {
        eprintln!("phantom: warning: {d}");
    }
    for n in &outcome.unchecked {
        eprintln!("phantom: note: {n}");
    }
    let timing = Timing::of(&outcome);
    eprintln!(
        "phantom: replayed {:.2} s of bag ({} messages, {} ticks) in {:.3} s: {:.1}× real time; \
         compute per cycle p50 {:.3} ms, p99 {:.3} ms",
        timing.bag_s,
        outcome.messages_in,
        outcome.ticks.len(),
        timing.wall_s,
        timing.realtime_factor,
        timing.p50_ms,
        timing.p99_ms
    );
    eprintln!("phantom: wrote {}", out.display());
    if let Some(dir) = &a.report {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let report_settings = ReportSettings {
            segment_s: a.segment_s,
            limits: [safety.max_v_m_s, safety.max_omega_rad_s],
            ..ReportSettings::default()
        };
        let report = Report::build(
            &outcome,
            &a.bag.display().to_string(),
            node,
            &report_settings,
        );
        let write = |name: &str, text: String| {
            let path = dir.join(name);
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
        };
        write("report.json", serde_json::to_string_pretty(&report)? + "\n")?;
        write("timing.json", serde_json::to_string_pretty(&timing)? + "\n")?;
        let (images, note) = match plots::draw(dir, &outcome, &report) {
            Ok(images) => (images, None),
            Err(e) => {
                eprintln!("phantom: warning: {e}");
                (Vec::new(), Some(e.to_string()))
            }
        };
        write(
            "report.html",
            plots::html(&report, &timing, &images, note.as_deref()),
        )?;
        if let Some(ag) = &report.agreement {
            eprintln!(
                "phantom: vs {}: {} pairs, RMSE v {:.4} m/s, ω {:.4} rad/s, {} bit-identical",
                a.recorded_cmd, ag.pairs, ag.rmse_v_m_s, ag.rmse_omega_rad_s, ag.identical
            );
        }
        eprintln!("phantom: report in {}", dir.join("report.html").display());
    }
    Ok(())
}
