//! The `under_canopy` and `row_change` nodes: Livox cloud + IMU (+ odometry) → occupancy grid →
//! encoder → frozen decoder → safety → `/cmd_vel`, at the model's control rate.
//!
//! Topics (remap with `-r`): subscribes `/livox/lidar` (PointCloud2, sensor QoS), `/bno055/imu`
//! (Imu, sensor QoS), `/dlio/odom_node/odom` (Odometry, sensor QoS); publishes `/cmd_vel`
//! (Twist, or TwistStamped with `stamped_cmd_vel`), `/phantom/grid` (OccupancyGrid, max over
//! height bands), `/phantom/diagnostics` (Float32MultiArray, labelled) and `/phantom/status`
//! (String, one JSON object per cycle). SIGINT/SIGTERM publish a zero command before exit.
use anyhow::Result;
use phantom_core::grid::GridSettings;
use phantom_core::row_change_route::RowChangeRouteSettings;
use phantom_core::safety::SafetySettings;
use phantom_policy::Task;
use serde::Deserialize;

use crate::grid_served::{GridNode, GridOutputs};
use crate::node_loop::{self, LoopSettings, ServedPipeline};
use crate::ros_params::{ServedParams, SAFETY_RUNTIME};
use crate::{node_common, params, ros_args::RosArgs};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};

/// Parameters of the grid-policy nodes (`under_canopy:` / `row_change:` in the params file).
#[derive(Debug, Clone, Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPolicyNodeParams {
    /// Folder with `encoder.onnx` and `decoder.onnx`; a relative path is looked up under the
    /// install prefix's `share/phantom/models`. Empty: the task's bundled model
    /// (`under_canopy`, `row_change_vq`).
    pub model_dir: String,
    /// Publish `geometry_msgs/TwistStamped` instead of `Twist` on `/cmd_vel`.
    pub stamped_cmd_vel: bool,
    /// Frame of the command and the grid.
    pub base_frame: String,
    /// Publish the grid on `/phantom/grid` after each cloud.
    pub publish_grid: bool,
    /// Run a control cycle as soon as each cloud's grid is built (event-driven, lowest latency)
    /// instead of on the model-rate timer. The safety filter still zeroes stale inputs on the
    /// timer.
    pub tick_on_cloud: bool,
    /// Latent variant the models must be (`lpc`, `vq-lpc`, `direct`). Unset: the model's.
    pub variant: String,
    /// Whether the decoder takes the last action. Unset: the model's.
    pub conditioned: bool,
    /// Occupancy grid. Its size, resolution, origin and height bands are the model's unless
    /// set (a set value must equal the model's).
    pub grid: GridSettings,
    /// Safety filter.
    pub safety: SafetySettings,
    /// `row_change` only: its route from the pose at start-up (`row_spacing_m`,
    /// `row_end_ahead_m`, ...; see `phantom_core::row_change_route`).
    pub row_change: RowChangeRouteSettings,
    /// ROS 2's own parameter; accepted so launch files may set it.
    pub use_sim_time: bool,
}

impl GridPolicyNodeParams {
    /// The pipeline's share of the parameters.
    pub fn pipeline_settings(&self) -> GridPolicySettings {
        GridPolicySettings {
            grid: self.grid.clone(),
            safety: self.safety.clone(),
            variant: self.variant.clone(),
            conditioned: self.conditioned,
            row_change: self.row_change.clone(),
        }
    }
}

/// What a grid-policy node runs with: its layered parameters with everything the model
/// states about itself applied ([`crate::model_params`]), and the model folder.
#[derive(Debug, Clone)]
pub struct Configured {
    /// The parameters.
    pub params: GridPolicyNodeParams,
    /// The model folder found.
    pub model_dir: std::path::PathBuf,
    /// The node's name.
    pub node: String,
}

/// Loads a grid-policy node's parameters (`default_name`'s layers, module `params`), finds
/// its model (`model_override` replaces `model_dir`, as the CLI's `--model` does) and takes
/// from it what it states about itself.
pub fn configure(
    task: Task,
    default_name: &str,
    args: &RosArgs,
    model_override: Option<&str>,
) -> Result<Configured> {
    let mut layered = params::load_layered::<GridPolicyNodeParams>(default_name, args)?;
    if let Some(m) = model_override {
        layered.settings.model_dir = m.to_owned();
    }
    if layered.settings.model_dir.is_empty() {
        layered.settings.model_dir = task.spec().bundled_model.to_owned();
    }
    let dir = node_common::find_model_dir(&layered.settings.model_dir)?;
    let encoder = dir.join("encoder.onnx");
    let contract = phantom_policy::read_contract(&encoder)?;
    crate::model_params::adopt_grid_policy(&mut layered, &contract, &dir)?;
    Ok(Configured {
        params: layered.settings,
        model_dir: dir,
        node: layered.node,
    })
}

impl Default for GridPolicyNodeParams {
    fn default() -> Self {
        let p = GridPolicySettings::default();
        Self {
            model_dir: String::new(),
            stamped_cmd_vel: false,
            base_frame: "base_link".into(),
            publish_grid: true,
            tick_on_cloud: false,
            variant: p.variant,
            conditioned: p.conditioned,
            grid: p.grid,
            safety: p.safety,
            row_change: p.row_change,
            use_sim_time: false,
        }
    }
}

pub use crate::node_loop::diag_layout;

impl ServedPipeline for GridPolicyPipeline {
    type Params = GridPolicyNodeParams;

    fn apply(&mut self, p: &GridPolicyNodeParams) -> Result<String, String> {
        let task = self.task();
        self.set_safety(&p.pipeline_settings(), task)
            .map_err(|e| e.to_string())?;
        Ok(format!(
            "safety limits now v ≤ {} m/s, |ω| ≤ {} rad/s",
            p.safety.max_v_m_s, p.safety.max_omega_rad_s
        ))
    }
}

/// Runs a grid-policy node until SIGINT/SIGTERM.
pub fn run(task: Task, default_name: &str, argv: Vec<String>) -> Result<()> {
    crate::memory::return_large_blocks_to_the_os();
    let args = RosArgs::parse(argv)?;
    let Configured {
        params: p,
        model_dir: dir,
        node: node_name,
    } = configure(task, default_name, &args, None)?;
    let settings = p.pipeline_settings();
    let config = settings.policy_config(task)?;
    let model_dir = dir.display().to_string();
    // Configure (and an activation after driving) loads the models and builds the pipeline.
    let mut make = |changed: Option<&GridPolicyNodeParams>| -> Result<GridPolicyPipeline> {
        let (policy, _) = node_common::load_policy(&model_dir, &config)?;
        node_loop::built(GridPolicyPipeline::new(&settings, task, policy)?, changed)
    };
    let served = ServedParams {
        runtime: SAFETY_RUNTIME,
        validate: |p: &GridPolicyNodeParams| p.safety.validate().map_err(|e| e.to_string()),
    };
    let loop_settings = LoopSettings {
        node: node_name,
        cmd_vel: Some((p.stamped_cmd_vel, p.base_frame.clone())),
        diagnostics: true,
        autostart: crate::params::node_level(default_name, &args)?.autostart,
    };
    let outputs = GridOutputs {
        base_frame: p.base_frame.clone(),
        publish_grid: p.publish_grid,
        tick_on_cloud: p.tick_on_cloud,
        fixed_diagnostics: vec![("model_dir".to_owned(), dir.display().to_string())],
        describe: format!(
            "models {} ({:?}, conditioned {})",
            dir.display(),
            config.variant,
            config.conditioned
        ),
    };
    node_loop::serve(&mut make, &p, served, &loop_settings, &args, |ros| {
        GridNode::<GridPolicyPipeline>::new(ros, outputs, &args)
    })
}
