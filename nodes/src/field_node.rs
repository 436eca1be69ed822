//! The `field` node: whole-field autonomy. The under-canopy policy down a row, the row end
//! from the grid and odometry, the row-change policy into the next row (a right turn through
//! the mirrored command path), the next row the other way, ..., a stop at the end of the last
//! row; failures detected, one recovery, then a wait for a person (`/phantom/resume`).
//! The decisions are `phantom_core::field_mission`'s; the pipeline is
//! [`FieldPipeline`]; this file is the wiring.
//!
//! Topics: those of the grid nodes (`crate::node_loop`), plus `/phantom/resume`
//! (std_msgs/String, subscribed: a person's note to continue after a wait). `/phantom/status`
//! carries the mission's phase, row, corridor, distance and reason in its `field` member.
use std::path::PathBuf;

use anyhow::{anyhow, Context as _, Result};
use phantom_core::field_mission::{FieldMissionSettings, FieldStatus, MissionEvent, Phase};
use phantom_core::grid::GridSettings;
use phantom_core::row_change_route::RowChangeRouteSettings;
use phantom_core::safety::SafetySettings;
use phantom_policy::Task;
use serde::{Deserialize, Serialize};

use crate::diagnostics::Level;
use crate::grid_policy_node::GridPolicyNodeParams;
use crate::grid_served::{GridNode, GridOutputs};
use crate::node_loop::{self, LoopSettings, ServedPipeline};
use crate::ros_params::{ServedParams, SAFETY_RUNTIME};
use crate::{node_common, params, ros_args::RosArgs};
use phantom_pipelines::field::{FieldPipeline, FieldPolicy};
use phantom_pipelines::grid_policy::GridPolicySettings;
use phantom_policy::action_support::ActionSupport;

/// Parameters of the field node (`field:` node section of `params/field.yaml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldNodeParams {
    /// The under-canopy model folder (relative: under `share/phantom/models`).
    pub under_canopy_model_dir: String,
    /// The row-change model folder. The default is the VQ-LPC one (OOD rate 0.0 in
    /// `phantom eval`); the LPC `row_change` is 77 % OOD.
    pub row_change_model_dir: String,
    /// Publish `geometry_msgs/TwistStamped` instead of `Twist` on `/cmd_vel`.
    pub stamped_cmd_vel: bool,
    /// Frame of the command and the grid.
    pub base_frame: String,
    /// Publish the grid on `/phantom/grid` after each cloud.
    pub publish_grid: bool,
    /// Run a control cycle as each cloud's grid is built instead of on the timer.
    pub tick_on_cloud: bool,
    /// Occupancy grid: both models' (a set value must equal theirs).
    pub grid: GridSettings,
    /// Safety filter (both policies and the recovery go through it).
    pub safety: SafetySettings,
    /// The row changes' route: `row_spacing_m` is the field's (measure it); the side, the
    /// row end and the skip are the mission's per turn.
    pub row_change: RowChangeRouteSettings,
    /// The mission: `rows`, `first_turn`, `skip`, the detectors and the recovery.
    pub field: FieldMissionSettings,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl Default for FieldNodeParams {
    fn default() -> Self {
        let g = GridPolicyNodeParams::default();
        Self {
            under_canopy_model_dir: String::new(),
            row_change_model_dir: String::new(),
            stamped_cmd_vel: g.stamped_cmd_vel,
            base_frame: g.base_frame,
            publish_grid: g.publish_grid,
            tick_on_cloud: g.tick_on_cloud,
            grid: g.grid,
            safety: g.safety,
            // The row change hands over 2 m inside the next row, not the 1 m it was trained
            // to reach: the under-canopy policy then starts on a settled heading (measured
            // in the twin: interventions 6 → 2 over 1.1 km, README "Whole field").
            row_change: RowChangeRouteSettings {
                goal_inside_m: 2.0,
                ..g.row_change
            },
            field: FieldMissionSettings::default(),
            use_sim_time: false,
        }
    }
}

/// One of the field node's two policies as configured: its pipeline's settings (the model's
/// variant, conditioning and grid adopted) and its model folder.
#[derive(Debug, Clone)]
pub struct ConfiguredPolicy {
    /// The pipeline's settings.
    pub settings: GridPolicySettings,
    /// The model folder found.
    pub model_dir: PathBuf,
}

impl ConfiguredPolicy {
    /// Loads the policy and its support.
    pub fn load(&self, task: Task) -> Result<FieldPolicy> {
        let config = self.settings.policy_config(task)?;
        let (policy, _) = node_common::load_policy(&self.model_dir.display().to_string(), &config)?;
        Ok(FieldPolicy {
            settings: self.settings.clone(),
            policy,
            support: ActionSupport::load(&self.model_dir)?,
        })
    }
}

/// What the field node runs with.
#[derive(Debug, Clone)]
pub struct FieldConfigured {
    /// The parameters, with the grid as the models state it.
    pub params: FieldNodeParams,
    /// The under-canopy policy.
    pub row: ConfiguredPolicy,
    /// The row-change policy.
    pub turn: ConfiguredPolicy,
    /// The node's name.
    pub node: String,
}

/// Loads the field node's parameters (`default_name`'s layers), finds both models and takes
/// from each what it states about itself; the two must agree on the grid.
pub fn configure_field(default_name: &str, args: &RosArgs) -> Result<FieldConfigured> {
    let layered = params::load_layered::<FieldNodeParams>(default_name, args)?;
    let p = layered.settings.clone();
    p.field
        .validate()
        .map_err(|e| anyhow!("field.{}: {}", e.field, e.reason))?;
    let one = |dir: &str, task: Task| -> Result<ConfiguredPolicy> {
        let dir = if dir.is_empty() {
            task.spec().bundled_model
        } else {
            dir
        };
        let dir = node_common::find_model_dir(dir)?;
        let contract = phantom_policy::read_contract(&dir.join("encoder.onnx"))?;
        let mut gp = layered.with_settings(GridPolicyNodeParams {
            model_dir: dir.display().to_string(),
            grid: p.grid.clone(),
            safety: p.safety.clone(),
            row_change: p.row_change.clone(),
            ..GridPolicyNodeParams::default()
        });
        crate::model_params::adopt_grid_policy(&mut gp, &contract, &dir)?;
        Ok(ConfiguredPolicy {
            settings: gp.settings.pipeline_settings(),
            model_dir: dir,
        })
    };
    let row = one(&p.under_canopy_model_dir, Task::UNDER_CANOPY)?;
    let turn = one(&p.row_change_model_dir, Task::ROW_CHANGE)?;
    if row.settings.grid != turn.settings.grid {
        return Err(anyhow!(
            "the models disagree on the grid: {} has {:?}, {} has {:?}; the field node feeds \
             both one cloud and judges the row end on the under-canopy model's grid",
            row.model_dir.display(),
            row.settings.grid,
            turn.model_dir.display(),
            turn.settings.grid
        ));
    }
    let mut params = p;
    params.grid = row.settings.grid.clone();
    Ok(FieldConfigured {
        params,
        row,
        turn,
        node: layered.node,
    })
}

/// A mission event as a log line.
pub fn event_text(e: &MissionEvent) -> String {
    let at = |p: &[f64; 2]| format!("({:.2}, {:.2})", p[0], p[1]);
    match e {
        MissionEvent::RowEnd { row, at: p } => format!("row {row}: end at {}", at(p)),
        MissionEvent::RowChangeStarted {
            row,
            direction,
            at: p,
        } => format!("row {row}: row change to the {direction:?} from {}", at(p)),
        MissionEvent::RowEntered { row, at: p } => format!("row {row}: entered at {}", at(p)),
        MissionEvent::Recovering { reason, at: p } => {
            format!("{reason} at {}: backing off, re-aligning, retrying", at(p))
        }
        MissionEvent::Retrying => "recovery done: retrying".to_owned(),
        MissionEvent::Intervention(i) => format!(
            "INTERVENTION: waiting for a person at ({:.2}, {:.2}) in {} {}: {} (publish on \
             /phantom/resume to continue)",
            i.x_m, i.y_m, i.phase, i.row, i.reason
        ),
        MissionEvent::Resumed => "resumed by a person".to_owned(),
        MissionEvent::Done { at: p } => format!("done: the last row's end at {}", at(p)),
    }
}

/// `/diagnostics` key/values, and a level and message that override the node's.
pub type FieldDiagnostics = (Vec<(String, String)>, Option<(Level, String)>);

/// The mission's values on `/diagnostics`, and its level and message when not driving.
pub fn field_diagnostics(f: &FieldStatus) -> FieldDiagnostics {
    let values = vec![
        ("phase".to_owned(), f.phase.name().to_owned()),
        ("row".to_owned(), format!("{} of {}", f.row, f.rows)),
        ("corridor".to_owned(), f.corridor.to_string()),
        ("distance_m".to_owned(), format!("{:.2}", f.distance_m)),
        (
            "row_distance_m".to_owned(),
            format!("{:.2}", f.row_distance_m),
        ),
        ("reason".to_owned(), f.reason.clone().unwrap_or_default()),
        ("recoveries".to_owned(), f.recoveries.to_string()),
        ("interventions".to_owned(), f.interventions.to_string()),
    ];
    let why = f.reason.clone().unwrap_or_default();
    let state = match f.phase {
        Phase::Waiting => Some((Level::Error, why)),
        Phase::Holding => Some((Level::Warn, format!("holding still: {why}"))),
        Phase::Recovery => Some((Level::Warn, format!("recovering: {why}"))),
        Phase::Done => Some((Level::Ok, format!("done: {} rows", f.rows))),
        Phase::Row | Phase::RowChange => None,
    };
    (values, state)
}

impl ServedPipeline for FieldPipeline {
    type Params = FieldNodeParams;
    const RESUMABLE: bool = true;

    fn apply(&mut self, p: &FieldNodeParams) -> Result<String, String> {
        self.set_safety(&p.safety).map_err(|e| e.to_string())?;
        Ok(format!(
            "safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
            p.safety.max_v_m_s, p.safety.max_omega_rad_s
        ))
    }
}

/// Builds the field pipeline of a configuration.
pub fn pipeline_of(c: &FieldConfigured) -> Result<FieldPipeline> {
    let row = c.row.load(Task::UNDER_CANOPY)?;
    let turn = c.turn.load(Task::ROW_CHANGE)?;
    if row.policy.control_rate_hz() != turn.policy.control_rate_hz() {
        return Err(anyhow!(
            "the models' control rates differ: {} Hz ({}) and {} Hz ({})",
            row.policy.control_rate_hz(),
            c.row.model_dir.display(),
            turn.policy.control_rate_hz(),
            c.turn.model_dir.display()
        ));
    }
    FieldPipeline::new(c.params.field.clone(), row, turn).context("the field pipeline")
}

/// Runs the field node until SIGINT/SIGTERM.
pub fn run(argv: Vec<String>) -> Result<()> {
    crate::memory::return_large_blocks_to_the_os();
    let args = RosArgs::parse(argv)?;
    let c = configure_field("field", &args)?;
    // Configure (and an activation after driving) loads both models and builds the mission.
    let mut make = |changed: Option<&FieldNodeParams>| node_loop::built(pipeline_of(&c)?, changed);
    let p = &c.params;
    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &FieldNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let f = &p.field;
    let loop_settings = LoopSettings {
        node: c.node.clone(),
        cmd_vel: Some((p.stamped_cmd_vel, p.base_frame.clone())),
        diagnostics: true,
        autostart: crate::params::node_level("field", &args)?.autostart,
    };
    let outputs = GridOutputs {
        base_frame: p.base_frame.clone(),
        publish_grid: p.publish_grid,
        tick_on_cloud: p.tick_on_cloud,
        fixed_diagnostics: vec![
            (
                "under_canopy_model_dir".to_owned(),
                c.row.model_dir.display().to_string(),
            ),
            (
                "row_change_model_dir".to_owned(),
                c.turn.model_dir.display().to_string(),
            ),
        ],
        describe: format!(
            "{} rows, first turn {:?}, skip {}, row spacing {} m; models {} and {}",
            f.rows,
            f.first_turn,
            f.skip,
            p.row_change.row_spacing_m,
            c.row.model_dir.display(),
            c.turn.model_dir.display()
        ),
    };
    node_loop::serve(&mut make, p, served, &loop_settings, &args, |ros| {
        GridNode::<FieldPipeline>::new(ros, outputs, &args)
    })
}
