//! Grid → encoder → frozen decoder → safety: the under-canopy and row-change pipeline.
//!
//! A cloud builds the occupancy grid as it arrives (levelled by the latest IMU orientation) and
//! writes the policy observation; each control tick runs the policy on the latest observation
//! (plus the last command for a conditioned decoder) and passes its (v, ω) through the safety
//! filter, which zeroes it when the cloud or IMU is stale. A cloud with a bad layout is reported
//! and dropped; the previous grid stays, and ages out through the safety filter.
use phantom_core::grid::{GridBuilder, GridError, GridSettings, Levelling};
use phantom_core::safety::{
    SafetyFilter, SafetyInput, SafetySettings, SafetyStatus, VelocityCommand,
};
use phantom_core::SettingsError;
use phantom_msgs::{Imu, OccupancyGrid, PointCloud2};
use phantom_policy::{
    GridGeometry, Policy, PolicyConfig, PolicyError, PolicyOutput, Task, Variant,
};

/// Settings of the grid-policy pipeline.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridPolicySettings {
    /// Occupancy grid.
    pub grid: GridSettings,
    /// Safety filter.
    pub safety: SafetySettings,
    /// Latent variant the node expects of its models (`lpc`, `vq-lpc`, `direct`).
    pub variant: String,
    /// Whether the decoder takes the last action.
    pub conditioned: bool,
}

impl Default for GridPolicySettings {
    fn default() -> Self {
        Self {
            grid: GridSettings::default(),
            safety: SafetySettings::default(),
            variant: "lpc".into(),
            conditioned: false,
        }
    }
}

impl GridPolicySettings {
    /// The model contract this configuration implies, for `task`.
    pub fn policy_config(&self, task: Task) -> Result<PolicyConfig, SettingsError> {
        let variant = match self.variant.as_str() {
            "lpc" => Variant::Lpc,
            "vq-lpc" => Variant::VqLpc,
            "direct" => Variant::Direct,
            other => {
                return Err(SettingsError::new(
                    "variant",
                    format!("`{other}` is not lpc, vq-lpc or direct"),
                ))
            }
        };
        let g = &self.grid;
        let grid = GridGeometry {
            resolution_m: g.resolution_m as f32,
            cells_x: g.cells_x,
            cells_y: g.cells_y,
            channels: u32::try_from(g.height_bands_m.len()).unwrap_or(u32::MAX),
        };
        let (c, x, y) = (grid.channels, grid.cells_x, grid.cells_y);
        let (obs_dim, obs_layout, obs_units) = if self.conditioned {
            (
                grid.len() + 2,
                format!("grid[{c}x{x}x{y}],last_action[2]"),
                "grid:occupancy_0_1,last_action:m_s|rad_s".to_string(),
            )
        } else {
            (
                grid.len(),
                format!("grid[{c}x{x}x{y}]"),
                "grid:occupancy_0_1".to_string(),
            )
        };
        Ok(PolicyConfig {
            task,
            variant,
            conditioned: self.conditioned,
            obs_dim,
            obs_layout,
            obs_units,
            grid: Some(grid),
            control_rate_hz: None,
            action_scale: None,
        })
    }
}

/// What went wrong with one input or one tick (the pipeline keeps running).
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The cloud could not become a grid (layout, orientation).
    #[error("cloud dropped: {0}")]
    Grid(#[from] GridError),
    /// The policy refused the observation or failed.
    #[error("policy step failed: {0}")]
    Policy(#[from] PolicyError),
}

/// One control tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    /// The command to publish (already safe).
    pub cmd: VelocityCommand,
    /// Why the safety filter changed it, if it did.
    pub status: SafetyStatus,
    /// The policy's output before safety, when it ran.
    pub policy: Option<PolicyOutput>,
    /// Stamp (ns) of the cloud whose grid the policy saw.
    pub grid_stamp_ns: Option<u64>,
}

/// The pipeline state.
#[derive(Debug)]
pub struct GridPolicyPipeline {
    grid: GridBuilder,
    policy: Policy,
    safety: SafetyFilter,
    levelling: Levelling,
    obs: Vec<f32>,
    grid_len: usize,
    conditioned: bool,
    grid_stamp_ns: Option<u64>,
    last_cmd: VelocityCommand,
}

impl GridPolicyPipeline {
    /// Builds the pipeline around a loaded, contract-checked policy.
    pub fn new(settings: &GridPolicySettings, policy: Policy) -> Result<Self, SettingsError> {
        let grid = GridBuilder::new(settings.grid.clone())?;
        let grid_len = grid.grid().observation_len();
        let conditioned = settings.conditioned;
        Ok(Self {
            safety: SafetyFilter::new(settings.safety.clone())?,
            obs: vec![0.0; grid_len + if conditioned { 2 } else { 0 }],
            grid,
            policy,
            levelling: Levelling::NONE,
            grid_len,
            conditioned,
            grid_stamp_ns: None,
            last_cmd: VelocityCommand::ZERO,
        })
    }

    /// The control rate the model states, Hz.
    pub fn control_rate_hz(&self) -> f32 {
        self.policy.control_rate_hz()
    }

    /// The latest latent (LPC mean or VQ codeword), for diagnostics.
    pub fn latent(&self) -> &[f32] {
        self.policy.latent()
    }

    /// Input ages for diagnostics.
    pub fn safety(&self) -> &SafetyFilter {
        &self.safety
    }

    /// A cloud arrived at `recv_ns`: build the grid and the observation.
    pub fn on_cloud(&mut self, cloud: &PointCloud2, recv_ns: u64) -> Result<(), PipelineError> {
        let stamp_ns = phantom_core::time::ns_from_time(&cloud.header.stamp).unwrap_or(recv_ns);
        let grid = self
            .grid
            .build_from_cloud(cloud, &self.levelling, stamp_ns)?;
        grid.write_observation(&mut self.obs[..self.grid_len])?;
        self.grid_stamp_ns = Some(stamp_ns);
        self.safety.note_input(SafetyInput::Cloud, recv_ns);
        Ok(())
    }

    /// An IMU sample arrived: its orientation levels the next grids.
    pub fn on_imu(&mut self, imu: &Imu, recv_ns: u64) -> Result<(), PipelineError> {
        self.levelling = self.grid.levelling_from_imu(&imu.orientation)?;
        self.safety.note_input(SafetyInput::Imu, recv_ns);
        Ok(())
    }

    /// Odometry arrived (the grid policy does not use it; the safety filter may require it).
    pub fn on_odom(&mut self, recv_ns: u64) {
        self.safety.note_input(SafetyInput::Odom, recv_ns);
    }

    /// The latest grid as a debug message.
    pub fn write_grid_msg(&self, msg: &mut OccupancyGrid) -> Result<(), GridError> {
        self.grid
            .grid()
            .write_occupancy_msg(phantom_core::grid::Channel::MaxOverBands, msg)
    }

    /// One control tick at `now_ns`. A policy failure becomes a zero command (and the error).
    pub fn tick(&mut self, now_ns: u64) -> (Cycle, Option<PipelineError>) {
        let mut error = None;
        let mut policy = None;
        let proposed = if self.grid_stamp_ns.is_some() {
            let last = [self.last_cmd.v_m_s as f32, self.last_cmd.omega_rad_s as f32];
            if self.conditioned {
                self.obs[self.grid_len] = last[0];
                self.obs[self.grid_len + 1] = last[1];
            }
            match self.policy.step(&self.obs, last) {
                Ok(out) => {
                    policy = Some(out);
                    VelocityCommand::new(f64::from(out.v_m_s), f64::from(out.omega_rad_s))
                }
                Err(e) => {
                    error = Some(PipelineError::Policy(e));
                    VelocityCommand::ZERO
                }
            }
        } else {
            VelocityCommand::ZERO
        };
        let (cmd, status) = self.safety.filter(proposed, now_ns);
        self.last_cmd = cmd;
        (
            Cycle {
                cmd,
                status,
                policy,
                grid_stamp_ns: self.grid_stamp_ns,
            },
            error,
        )
    }

    /// The zero command for shutdown (latches the safety filter).
    pub fn stop(&mut self) -> VelocityCommand {
        self.last_cmd = self.safety.stop();
        self.last_cmd
    }
}
