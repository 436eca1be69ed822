//! A whole field driven in the twin through the field node's pipeline: the twin at 50 Hz
//! with its IMU and odometry each step, a LiDAR scan of the field's stems turned into a Livox
//! cloud at the model's rate, the pipeline's tick 1 ms after it (as a live node's), and a
//! person who helps at each wait for one (the robot put back on a row's centre line, as the
//! field crew would, then `/phantom/resume`). Everything the node would receive or publish is
//! handed to a sink (`phantom demo` writes it to a bag, which `phantom replay` re-runs).
//! Pure and deterministic: the seed of `rng` and the world decide everything.
use anyhow::{anyhow, Result};
use phantom_core::expert::TurnDirection;
use phantom_core::field_mission::{Intervention, MissionEvent, Phase};
use phantom_core::twin::{Twin, TwinInput, TwinState};
use phantom_core::world::{CircleIndex, Field, FieldSettings, Footprint, LidarEmulator, Pose2};
use phantom_msgs::{Imu, Odometry, PointCloud2};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use phantom_pipelines::field::{FieldCycle, FieldPipeline, OodCounts};
use phantom_pipelines::NodePipeline;

/// Twin step, s.
pub const STEP_S: f64 = 0.02;

/// The field and where the mission starts in it.
#[derive(Debug, Clone)]
pub struct FieldWorld {
    /// The field.
    pub field: Field,
    /// The corridor the robot starts at (its mouth at field x = 0, facing +x).
    pub start_corridor: u32,
    /// The side of the mission's first turn (its `field.first_turn`): the corridors it
    /// drives lie that way from the start.
    pub first_turn: TurnDirection,
    /// The robot starts this far before the first plants, m.
    pub start_back_m: f64,
}

/// When a drive starts and gives up, and the seed of its LiDAR noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Simulated time, s.
    pub max_s: f64,
    /// Interventions.
    pub max_interventions: usize,
    /// The clock at the start, ns.
    pub t0_ns: u64,
    /// Seed of the LiDAR emulation's noise.
    pub seed: u64,
}

/// What the drive hands its sink, in time order.
#[derive(Debug)]
pub enum Sample<'a> {
    /// An IMU sample at `t_ns`.
    Imu(&'a Imu, u64),
    /// Odometry at `t_ns`.
    Odom(&'a Odometry, u64),
    /// A cloud at `t_ns`.
    Cloud(&'a PointCloud2, u64),
    /// The pipeline's tick at `t_ns`.
    Tick(&'a FieldCycle, u64),
    /// A person resumed the mission at `t_ns` (`/phantom/resume`).
    Resume(&'a str, u64),
}

/// One row change's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct TurnOutcome {
    /// Its side.
    pub direction: TurnDirection,
    /// Into the next row with no failure on the way.
    pub success: bool,
}

/// What a drive did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FieldRun {
    /// Distance the twin drove (the person's placements not counted), m.
    pub distance_m: f64,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Contacts of the footprint with a stem (each new contact once).
    pub stem_hits: u32,
    /// Contacts with an obstacle (clutter).
    pub obstacle_hits: u32,
    /// Where each stem contact began, m.
    #[serde(skip)]
    pub stem_hits_at: Vec<[f64; 2]>,
    /// Waits for a person.
    pub interventions: Vec<Intervention>,
    /// Recoveries started.
    pub recoveries: u32,
    /// Row changes.
    pub turns: Vec<TurnOutcome>,
    /// The mission finished the last row.
    pub done: bool,
    /// Rows finished (row ends reached).
    pub rows_finished: u32,
    /// The policies' commands judged against their supports.
    pub ood: OodCounts,
    /// The twin's (x, y) at each tick.
    #[serde(skip)]
    pub trajectory: Vec<[f64; 2]>,
    /// The mission's events with their times, ns.
    #[serde(skip)]
    pub events: Vec<(u64, MissionEvent)>,
}

/// One randomized field of the benchmark and the row-change comparison (seeded): row spacing
/// 0.70–0.82 m; curvature up to ±`max_curvature_per_m` (the rows' slope at their end is
/// κ·L: the under-canopy model trained on 6 m rows with ±0.02 /m, so ±0.12); gaps (a gap starts
/// at 0.5–3 % of the plants); and up to three small objects (3–8 cm) near the corridors' edges
/// (clutter).
pub fn random_field(seed: u64, row_length_m: f64, max_curvature_per_m: f64) -> FieldSettings {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5eed_f1e1d);
    let k = max_curvature_per_m.abs().max(1e-9);
    let mut s = FieldSettings {
        row_spacing_m: rng.random_range(0.70..0.82),
        row_length_m,
        row_curvature_per_m: rng.random_range(-k..k),
        gap_probability: rng.random_range(0.005..0.03),
        ..FieldSettings::default()
    };
    s.obstacles.count = rng.random_range(0..4);
    s.obstacles.diameter_m = [0.03, 0.08];
    s.obstacles.lateral_offset_m = 0.2;
    s
}

impl FieldWorld {
    /// The field of `settings` with `rows` corridors (`rows + 1` rows of stems, seeded), the
    /// robot starting at the first turn's far side: corridor 0 for a first turn to the left,
    /// the last one for a first turn to the right.
    pub fn generate(
        settings: FieldSettings,
        rows: u32,
        first_turn: TurnDirection,
        seed: u64,
    ) -> Result<Self> {
        let settings = FieldSettings {
            rows: rows + 1,
            ..settings
        };
        let field = Field::generate(&settings, &mut Pcg64Mcg::seed_from_u64(seed))
            .map_err(|e| anyhow!("field: {e}"))?;
        let start_corridor = match first_turn {
            TurnDirection::Left => 0,
            TurnDirection::Right => field.corridors() - 1,
        };
        Ok(Self {
            field,
            start_corridor,
            first_turn,
            start_back_m: 0.5,
        })
    }

    /// The pose the robot starts at.
    pub fn start(&self) -> Pose2 {
        self.field
            .corridor_entry(self.start_corridor, self.start_back_m)
    }

    /// The world corridor of the mission's corridor `k` (counted from the start toward the
    /// first turn's side), if the field has it.
    pub fn corridor(&self, k: u32) -> Option<u32> {
        match self.first_turn {
            TurnDirection::Left => Some(self.start_corridor + k),
            TurnDirection::Right => self.start_corridor.checked_sub(k),
        }
        .filter(|c| *c < self.field.corridors())
    }

    /// Where a person puts the robot back: in mission row `row` (corridor `k`), on its
    /// centre line at field x `x_m` (clamped inside the row), facing the row's direction.
    pub fn placed(&self, k: u32, row: u32, x_m: f64) -> Option<Pose2> {
        let c = self.corridor(k)?;
        let l = self.field.settings().row_length_m;
        let x = x_m.clamp(0.5, (l - 0.5).max(0.5));
        let (px, py) = self.field.corridor_point(c, x);
        // Along the corridor's tangent (a curved row turns), in the row's direction.
        let (ax, ay) = self.field.corridor_point(c, x - 0.05);
        let (bx, by) = self.field.corridor_point(c, x + 0.05);
        let theta = (by - ay).atan2(bx - ax)
            + if row.is_multiple_of(2) {
                0.0
            } else {
                std::f64::consts::PI
            };
        Some(Pose2 {
            x_m: px,
            y_m: py,
            theta_rad: theta,
        })
    }

    /// The field x of a world point.
    pub fn field_x(&self, x_m: f64, y_m: f64) -> f64 {
        let p = &self.field.settings().pose;
        let (s, c) = p.theta_rad.sin_cos();
        c * (x_m - p.x_m) + s * (y_m - p.y_m)
    }
}

/// Counts new contacts of the footprint with the cylinders of one index.
struct Contacts {
    index: CircleIndex,
    touching: bool,
    count: u32,
}

impl Contacts {
    fn new(circles: &[phantom_core::world::Circle]) -> Self {
        Self {
            index: CircleIndex::new(circles.to_vec(), 0.25),
            touching: false,
            count: 0,
        }
    }

    /// Whether a new contact began at `pose`.
    fn update(&mut self, footprint: &Footprint, pose: &Pose2) -> bool {
        let now = !self.index.circles().is_empty() && footprint.collides(&self.index, pose);
        let new = now && !self.touching;
        self.count += u32::from(new);
        self.touching = now;
        new
    }
}

/// The person's help after intervention `i`: the robot back on the centre line of the row it
/// was in (a wait in a row change: they finish the turn, into the next row's mouth), at rest.
fn put_back(
    pipeline: &FieldPipeline,
    twin: &mut Twin,
    world: &FieldWorld,
    i: &Intervention,
) -> Result<()> {
    let st = pipeline.mission().status();
    let pose = if i.phase == "row_change" {
        let l = world.field.settings().row_length_m;
        let (end, inward) = if st.row.is_multiple_of(2) {
            (l, -1.0)
        } else {
            (0.0, 1.0)
        };
        world.placed(
            st.corridor + pipeline.mission().settings().skip + 1,
            st.row + 1,
            end + inward,
        )
    } else {
        let s = twin.state();
        world.placed(st.corridor, st.row, world.field_x(s.x_m, s.y_m))
    }
    .ok_or_else(|| anyhow!("no corridor to put the robot back in after {i:?}"))?;
    twin.set_state(TwinState::at_rest(pose));
    Ok(())
}

/// Drives `world` with `pipeline` in `twin`, handing every message to `sink`, until the
/// mission is done or a limit is reached.
pub fn drive_field(
    pipeline: &mut FieldPipeline,
    twin: &mut Twin,
    world: &FieldWorld,
    lidar: &LidarEmulator,
    limits: &DriveLimits,
    sink: &mut dyn FnMut(Sample<'_>) -> Result<()>,
) -> Result<FieldRun> {
    let t0_ns = limits.t0_ns;
    let rng = &mut Pcg64Mcg::seed_from_u64(limits.seed);
    let period = ((1.0 / f64::from(pipeline.control_rate_hz())) / STEP_S)
        .round()
        .max(1.0) as u64;
    let start = world.start();
    twin.set_state(TwinState::at_rest(start));
    let footprint = Footprint::default();
    let mut stems = Contacts::new(world.field.stems());
    let mut obstacles = Contacts::new(world.field.obstacles());
    let (mut ranges, mut points) = (Vec::new(), Vec::new());
    let mut run = FieldRun::default();
    let mut cmd = TwinInput::default();
    let mut t_ns = t0_ns;
    let steps = (limits.max_s / STEP_S) as u64;
    let mut turning: Option<(TurnDirection, bool)> = None;
    let mut help: Option<Intervention> = None;
    for k in 0..steps {
        if let Some(i) = help.take() {
            put_back(pipeline, twin, world, &i)?;
            let odom = phantom_pipelines::sensors::odometry(twin.state(), t_ns);
            sink(Sample::Odom(&odom, t_ns))?;
            pipeline.on_odom(&odom, t_ns);
            let note = format!("put back on the centre line after: {}", i.reason);
            sink(Sample::Resume(&note, t_ns))?;
            if let Some(events) = pipeline.resume(t_ns) {
                run.events.extend(events.into_iter().map(|e| (t_ns, e)));
            }
            cmd = TwinInput::default();
            turning = None;
        }
        let s = *twin.state();
        let pose = Pose2 {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
        };
        let imu = phantom_pipelines::sensors::imu(&s, t_ns);
        sink(Sample::Imu(&imu, t_ns))?;
        pipeline
            .on_imu(&imu, t_ns)
            .map_err(|e| anyhow!("imu: {e}"))?;
        let odom = phantom_pipelines::sensors::odometry(&s, t_ns);
        sink(Sample::Odom(&odom, t_ns))?;
        pipeline.on_odom(&odom, t_ns);
        if k % period == 0 {
            lidar.scan(world.field.index(), &pose, rng, &mut ranges, &mut points);
            let cloud = phantom_pipelines::sensors::livox_cloud_of(&points, t_ns);
            sink(Sample::Cloud(&cloud, t_ns))?;
            pipeline
                .on_cloud(&cloud, t_ns)
                .map_err(|e| anyhow!("cloud: {e}"))?;
            let tick_ns = t_ns + 1_000_000;
            let (fc, err) = pipeline.tick(tick_ns);
            if let Some(e) = err {
                return Err(anyhow!("policy: {e}"));
            }
            sink(Sample::Tick(&fc, tick_ns))?;
            cmd = TwinInput::new(fc.cycle.cmd.v_m_s, fc.cycle.cmd.omega_rad_s);
            run.trajectory.push([s.x_m, s.y_m]);
            for e in &fc.events {
                match e {
                    MissionEvent::RowChangeStarted { direction, .. } => {
                        turning = Some((*direction, true));
                    }
                    MissionEvent::Recovering { .. } => {
                        if let Some(t) = &mut turning {
                            t.1 = false;
                        }
                    }
                    MissionEvent::RowEntered { .. } => {
                        if let Some((direction, success)) = turning.take() {
                            run.turns.push(TurnOutcome { direction, success });
                        }
                    }
                    MissionEvent::RowEnd { .. } => run.rows_finished += 1,
                    MissionEvent::Intervention(i) => {
                        if let Some((direction, _)) = turning.take() {
                            run.turns.push(TurnOutcome {
                                direction,
                                success: false,
                            });
                        }
                        help = Some(i.clone());
                    }
                    _ => {}
                }
                run.events.push((tick_ns, e.clone()));
            }
            if fc.field.phase == Phase::Done {
                run.done = true;
                break;
            }
            if fc.field.interventions as usize >= limits.max_interventions {
                break;
            }
        }
        let next = twin.step(cmd, STEP_S);
        run.distance_m += (next.x_m - s.x_m).hypot(next.y_m - s.y_m);
        let at = Pose2 {
            x_m: next.x_m,
            y_m: next.y_m,
            theta_rad: next.theta_rad,
        };
        if stems.update(&footprint, &at) {
            run.stem_hits_at.push([at.x_m, at.y_m]);
        }
        obstacles.update(&footprint, &at);
        t_ns += (STEP_S * 1e9) as u64;
    }
    let st = pipeline.mission().status();
    run.interventions = pipeline.mission().interventions().to_vec();
    run.recoveries = st.recoveries;
    run.stem_hits = stems.count;
    run.obstacle_hits = obstacles.count;
    run.duration_s = (t_ns - t0_ns) as f64 * 1e-9;
    run.ood = pipeline.ood();
    Ok(run)
}
