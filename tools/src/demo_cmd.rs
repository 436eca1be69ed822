//! `phantom demo`: the README's main job on embedded defaults — no robot, no ROS install.
//!
//! With no arguments it drives the whole field (`--task field`, [`crate::demo_field`]): the
//! bundled models through the field node's pipeline, down each row and through the row change
//! into the next, nothing placed, one continuous drive. With `--task under-canopy` it drives the
//! bundled under-canopy model down a few crop rows, the twin placed at each row's start (the
//! field world's stems seen by the 2D multi-channel LiDAR emulation, turned into Livox-layout
//! clouds so they take the real cloud path); with `--task row-change` the bundled row-change
//! model, one left row change from 1 m before a row end, its route fixed by the first odometry
//! pose, as on the robot. Every run is recorded to a bag exactly as the robot's recorder would
//! (clouds, IMU, odometry, `/cmd_vel`, `/phantom/status`), then replayed through `phantom
//! replay`, which must reproduce every command bit for bit (the pipeline is the live node's),
//! and reported.
use std::path::PathBuf;

use anyhow::{anyhow, Context as _, Result};
use clap::Args;
use phantom::grid_policy_node::configure;
use phantom::node_common::load_policy;
use phantom::ros_args::RosArgs;
use phantom::{install_layout, params};
use phantom_bag::{BagWriter, QosProfile, WriterSettings};
use phantom_core::twin::{Twin, TwinInput, TwinParams, TwinState};
use phantom_core::world::row_change_path::{
    row_change_path, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M, ROW_CHANGE_START_M,
};
use phantom_core::world::{
    Field, FieldSettings, Footprint, GoalRegion, LidarEmulator, LidarSettings, Pose2,
};
use phantom_msgs::{Imu, Odometry, StringMsg, Twist};
use phantom_pipelines::grid_policy::GridPolicyPipeline;
use phantom_policy::{NodeKind, RouteSource, Task};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::node_choice::{NodeChoice, Spelling};
use crate::replay_cmd::{grid_policy_node, ReplayArgs};

/// Arguments of `phantom demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Where the bag, the replay and the report go.
    #[arg(long, default_value = "phantom-demo")]
    pub out_dir: PathBuf,
    /// What to drive: `field` (the whole field through the field node's pipeline: rows
    /// joined by row changes, no placing), `under-canopy` (down each row, placed at each row's
    /// start) or `row-change` (from a row's end into the next row on the left).
    #[arg(long, value_parser = demo_nodes(), default_value = "field")]
    pub task: NodeChoice,
    /// Model folder (default: the bundled one of the task's node).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The node's params file (default: the bundled `params/under_canopy.yaml` or
    /// `params/row_change.yaml`).
    #[arg(long)]
    pub params: Option<String>,
    /// Rows (corridors) to drive (default 3; a row change is one maneuver per run).
    #[arg(long)]
    pub rows: Option<u32>,
    /// `--task field`: the side of the first row change (`left` | `right`).
    #[arg(long, value_enum, default_value_t = Side::Left)]
    pub first_turn: Side,
    /// `--task field`: drive this many randomized fields (seeds `--seed` on; gaps, curvature,
    /// clutter, spacing 0.70–0.82 m) without bags, and print the benchmark's figures.
    #[arg(long)]
    pub fields: Option<u32>,
    /// `--task field`: drive a randomized field (as the benchmark's, seed `--seed`) instead of
    /// the default one.
    #[arg(long)]
    pub randomize: bool,
    /// `--task field --fields K` or `--randomize`: row length of the randomized fields, m.
    #[arg(long, default_value_t = 30.0)]
    pub row_length_m: f64,
    /// `--task field --fields K`: the rows' curvature is drawn within ± this, 1/m (their slope
    /// at the end is κ·L; training saw ±0.02 /m on 6 m rows: ±0.12).
    #[arg(long, default_value_t = 0.006)]
    pub max_curvature_per_m: f64,
    /// Print the benchmark's figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// `--task field --fields K`: print the benchmark's figures as the README's markdown
    /// table (one row; `phantom figures`).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
    /// Time limit per row, s.
    #[arg(long, default_value_t = 60.0)]
    pub max_row_s: f64,
    /// Seed of the field.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The LiDAR emulation: `planes` (the training's three horizontal planes of 180 beams,
    /// returns only) or `mid360` (a Livox Mid-360's field of view in 20,000 rays a scan, each
    /// ray a point, a miss at the origin as the Livox driver publishes it; `--task
    /// under-canopy` and `row-change` only).
    #[arg(long, value_enum, default_value_t = DemoLidar::Planes)]
    pub lidar: DemoLidar,
}

/// What `phantom demo` drives: the node of each task that runs on the grid-policy node (its
/// bundled model in the twin's field), or the whole field.
fn demo_nodes() -> impl clap::builder::TypedValueParser<Value = NodeChoice> {
    let grid_tasks = Task::ALL
        .iter()
        .filter(|t| t.spec().node == NodeKind::GridPolicy)
        .map(|t| NodeChoice::Task(*t));
    NodeChoice::value_parser(
        grid_tasks.chain([NodeChoice::Field]).collect(),
        Spelling::Cli,
    )
}

/// A turn's side on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// Left.
    Left,
    /// Right.
    Right,
}

/// The demo's LiDAR emulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoLidar {
    /// `LidarSettings::default()`: the three planes Stage II trains on; returns only.
    Planes,
    /// `LidarSettings::mid360()`: full 20,000-point clouds.
    Mid360,
}

const STEP_S: f64 = 0.02;
const T0_NS: u64 = 1_700_000_000_000_000_000;

/// The twin of the package's `params/twin.yaml`.
pub(crate) fn load_twin() -> Result<Twin> {
    let twin_file = install_layout::resolve("twin.yaml", "params")
        .ok_or_else(|| anyhow!("params/twin.yaml not found"))?;
    let twin_params: TwinParams = params::load(
        "twin",
        &RosArgs {
            params_files: vec![twin_file],
            ..RosArgs::default()
        },
    )?;
    Twin::new(&twin_params).map_err(|e| anyhow!("twin: {e}"))
}

/// Runs `phantom demo`.
pub fn run(a: DemoArgs) -> Result<()> {
    let task = match a.task {
        NodeChoice::Task(task) => task,
        NodeChoice::Field => return crate::demo_field::run(&a),
        NodeChoice::NmpcExpert => return Err(anyhow!("the NMPC expert has no demo")),
        NodeChoice::Twin | NodeChoice::Record => {
            return Err(anyhow!("the {} node has no demo", a.task.name()))
        }
    };
    // The grid tasks' nodes; the waypoint task is refused here.
    let node = grid_policy_node(task)?;
    // The package's params for the node are layered in by `configure`, as for the node.
    let params_files = match &a.params {
        Some(name) => vec![install_layout::resolve(name, "params")
            .ok_or_else(|| anyhow!("params file {name} not found"))?],
        None => Vec::new(),
    };
    let ros_args = RosArgs {
        params_files: params_files.clone(),
        ..RosArgs::default()
    };
    let model = a.model.as_ref().map(|m| m.display().to_string());
    let configured = configure(task, node, &ros_args, model.as_deref())?;
    let mut p = configured.params;
    p.model_dir = configured.model_dir.display().to_string();
    let field_settings = FieldSettings::default();
    if task.spec().route == RouteSource::RowChange {
        // The operator measures the spacing and sets it; here it is the field's.
        p.row_change.row_spacing_m = field_settings.row_spacing_m;
        p.row_change.row_end_ahead_m = ROW_CHANGE_START_M;
    }
    let settings = p.pipeline_settings();
    let twin = load_twin()?;
    let mut rng = Pcg64Mcg::seed_from_u64(a.seed);
    let field = Field::generate(&field_settings, &mut rng).map_err(|e| anyhow!("field: {e}"))?;
    let lidar = LidarEmulator::new(match a.lidar {
        DemoLidar::Planes => LidarSettings::default(),
        DemoLidar::Mid360 => LidarSettings::mid360(),
    })
    .map_err(|e| anyhow!("lidar: {e}"))?;
    let footprint = Footprint::default();

    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let bag = a.out_dir.join("demo.mcap");
    let mut w = BagWriter::create(&bag, WriterSettings::default())?;
    w.add_topic::<phantom_msgs::PointCloud2>("/livox/lidar", &[QosProfile::sensor_data()])?;
    w.add_topic::<Imu>("/bno055/imu", &[QosProfile::sensor_data()])?;
    w.add_topic::<Odometry>("/dlio/odom_node/odom", &[QosProfile::sensor_data()])?;
    w.add_topic::<Twist>("/cmd_vel", &[QosProfile::reliable()])?;
    w.add_topic::<StringMsg>("/phantom/status", &[QosProfile::reliable()])?;

    // One pipeline for the whole bag, as the node and its replay run it.
    let (policy, _) = load_policy(&p.model_dir, &settings.policy_config(task)?)?;
    let pipeline = GridPolicyPipeline::new(&settings, task, policy)?;
    let period = ((1.0 / f64::from(pipeline.control_rate_hz())) / STEP_S)
        .round()
        .max(1.0) as u64;
    let mut t_ns = T0_NS;
    let mut outcomes = Vec::new();
    let route = task.spec().route;
    let rows = match route {
        RouteSource::None => a.rows.unwrap_or(3).min(field.corridors()),
        RouteSource::Topics => return Err(anyhow!("{task}: its routes come from topics")),
        // The route is fixed by the first odometry pose of the node's run, and the replay
        // runs the whole bag through one pipeline: one maneuver per bag, as on the robot.
        RouteSource::RowChange => match a.rows {
            None | Some(1) => 1,
            Some(n) => {
                return Err(anyhow!(
                    "--rows {n}: a row change demo drives one maneuver (its route is fixed by \
                     the first odometry pose, and its replay runs the whole bag); run it again \
                     with another --seed"
                ))
            }
        },
    };
    let mut drive = RowDrive {
        twin,
        pipeline,
        bag: w,
        field: &field,
        lidar,
        lidar_kind: a.lidar,
        footprint,
        rng,
        period,
        ranges: Vec::new(),
        points: Vec::new(),
    };
    for row in 0..rows {
        let (start, goal) = match route {
            RouteSource::Topics => unreachable!("refused with the rows"),
            RouteSource::None => (
                field.corridor_entry(row, 0.5),
                field.end_of_row_goal(row, 0.3, 0.4),
            ),
            // The training task's maneuver: from the nominal path's start, 1 m before the row
            // end, to the goal inside the next row.
            RouteSource::RowChange => (
                row_change_path(&field, row).at(0.0),
                field
                    .next_row_goal(
                        row,
                        true,
                        ROW_CHANGE_GOAL_INSIDE_M,
                        ROW_CHANGE_GOAL_RADIUS_M,
                    )
                    .ok_or_else(|| anyhow!("row {row} has no neighbour on the left"))?,
            ),
        };
        drive.twin.set_state(TwinState::at_rest(start));
        let steps = (a.max_row_s / STEP_S) as u64;
        let (outcome, driven_m) = drive.drive(&goal, steps, &mut t_ns)?;
        println!("row {row}: {outcome} after {driven_m:.1} m");
        outcomes.push(outcome);
        t_ns += 1_000_000_000;
    }
    drive.bag.finish()?;
    let goals = outcomes.iter().filter(|o| **o == "goal").count();
    println!(
        "drove {} rows in the twin: {goals} reached {}; recorded {}",
        outcomes.len(),
        task.spec().goal,
        bag.display()
    );

    let report = a.out_dir.join("report");
    crate::replay_cmd::run(ReplayArgs::for_demo(
        bag,
        params_files.first().cloned(),
        a.model.clone(),
        a.out_dir.join("replay.mcap"),
        report.clone(),
        NodeChoice::Task(task),
    ))?;
    println!(
        "look at: {} (open it in a browser), {} and {} (open them in Foxglove)",
        report.join("report.html").display(),
        a.out_dir.join("demo.mcap").display(),
        a.out_dir.join("replay.mcap").display()
    );
    Ok(())
}

/// What drives the demo's rows: the twin, the node's pipeline and the bag it is recorded to,
/// and the field as the LiDAR emulation sees it.
struct RowDrive<'a> {
    twin: Twin,
    pipeline: GridPolicyPipeline,
    bag: BagWriter,
    field: &'a Field,
    lidar: LidarEmulator,
    lidar_kind: DemoLidar,
    footprint: Footprint,
    rng: Pcg64Mcg,
    /// Twin steps per control tick.
    period: u64,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
}

impl RowDrive<'_> {
    /// Drives from the twin's current state for at most `steps` twin steps, recording every
    /// input and tick at bag time `*t_ns_io` (advanced as it goes), until the goal is reached
    /// or the footprint touches a stem; returns the outcome and the distance driven, m.
    fn drive(
        &mut self,
        goal: &GoalRegion,
        steps: u64,
        t_ns_io: &mut u64,
    ) -> Result<(&'static str, f64)> {
        let mut t_ns = *t_ns_io;
        let mut cmd = TwinInput::default();
        let mut outcome = "timeout";
        let mut driven_m = 0.0;
        for k in 0..steps {
            let s = *self.twin.state();
            let pose = Pose2 {
                x_m: s.x_m,
                y_m: s.y_m,
                theta_rad: s.theta_rad,
            };
            let imu = phantom_pipelines::sensors::imu(&s, t_ns);
            self.bag.write("/bno055/imu", &imu, t_ns, t_ns)?;
            self.pipeline
                .on_imu(&imu, t_ns)
                .map_err(|e| anyhow!("imu: {e}"))?;
            let odom = phantom_pipelines::sensors::odometry(&s, t_ns);
            self.bag.write("/dlio/odom_node/odom", &odom, t_ns, t_ns)?;
            self.pipeline.on_odom(&odom, t_ns);
            if k % self.period == 0 {
                match self.lidar_kind {
                    DemoLidar::Planes => self.lidar.scan(
                        self.field.index(),
                        &pose,
                        &mut self.rng,
                        &mut self.ranges,
                        &mut self.points,
                    ),
                    DemoLidar::Mid360 => {
                        self.lidar.scan_ranges(
                            self.field.index(),
                            &pose,
                            &mut self.rng,
                            &mut self.ranges,
                        );
                        self.lidar
                            .points_with_misses(&self.ranges, &mut self.points);
                    }
                }
                let cloud = phantom_pipelines::sensors::livox_cloud_of(&self.points, t_ns);
                self.bag.write("/livox/lidar", &cloud, t_ns, t_ns)?;
                self.pipeline
                    .on_cloud(&cloud, t_ns)
                    .map_err(|e| anyhow!("cloud: {e}"))?;
                // The node's tick comes after its inputs; 1 ms later, as a live node would.
                let tick_ns = t_ns + 1_000_000;
                let (cycle, err) = self.pipeline.tick(tick_ns);
                if let Some(e) = err {
                    return Err(anyhow!("policy: {e}"));
                }
                cmd = TwinInput::new(cycle.cmd.v_m_s, cycle.cmd.omega_rad_s);
                let twist = Twist::planar(cmd.v_m_s, cmd.omega_rad_s);
                self.bag.write("/cmd_vel", &twist, tick_ns, tick_ns)?;
                let status = phantom_pipelines::status::CycleStatus::of(&cycle, tick_ns, None);
                self.bag.write(
                    "/phantom/status",
                    &StringMsg {
                        data: status.to_json(),
                    },
                    tick_ns,
                    tick_ns,
                )?;
            }
            let before = *self.twin.state();
            let next = self.twin.step(cmd, STEP_S);
            driven_m += (next.x_m - before.x_m).hypot(next.y_m - before.y_m);
            t_ns += (STEP_S * 1e9) as u64;
            if self.footprint.collides(
                self.field.index(),
                &Pose2 {
                    x_m: next.x_m,
                    y_m: next.y_m,
                    theta_rad: next.theta_rad,
                },
            ) {
                outcome = "collision";
                break;
            }
            if goal.contains(next.x_m, next.y_m) {
                outcome = "goal";
                break;
            }
        }
        *t_ns_io = t_ns;
        Ok((outcome, driven_m))
    }
}
