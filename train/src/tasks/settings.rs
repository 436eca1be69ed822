//! What a Stage II task params file holds (`phantom train stage2 --task-params FILE`, `phantom
//! eval --task-params FILE`): the reward weights, the episodes' domain randomization (thesis
//! §2.3) and the fields' size. Stage I's twin mode (`phantom train stage1 --mode twin
//! --task-params FILE`) draws its twins from the same randomization. The defaults are what the
//! bundled models were trained and are evaluated with; `train/params/stage2_task.yaml` writes
//! them out, a test checks it.
use std::path::Path;

use anyhow::Context as _;
use phantom_core::SettingsError;
use rand::RngExt;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use super::rewards::RewardWeights;
use super::waypoint::WAYPOINT_TOLERANCE_M;

/// Ranges `[min, max]` drawn uniformly per episode (min = max: a constant, no draw).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeRandomization {
    /// Wheel-slip efficiency of forward speed, η_v. Default [0.85, 1.0].
    pub v_efficiency: [f64; 2],
    /// Wheel-slip efficiency of yaw rate, η_ω. Default [0.8, 1.0].
    pub omega_efficiency: [f64; 2],
    /// Constant external force along the world's x, N. Default [−3, 3].
    pub force_x_n: [f64; 2],
    /// Constant external force along the world's y, N. Default [−3, 3].
    pub force_y_n: [f64; 2],
    /// Probability of a sudden yaw-rate kick per control step (10 Hz). Default 0.01.
    pub impulse_probability: f64,
    /// The kick added to the yaw rate, rad/s. Default [−0.5, 0.5].
    pub impulse_yaw_rate_rad_s: [f64; 2],
    /// LiDAR range noise standard deviation, m (grid tasks). Default 0.02.
    pub lidar_noise_std_m: f64,
    /// LiDAR dropout probability (grid tasks). Default 0.05.
    pub lidar_dropout: f64,
    /// Field origin offset in x and in y, m. Default [−2, 2].
    pub field_offset_m: [f64; 2],
    /// Row heading in the world, rad. Default [−3.14, 3.14].
    pub row_heading_rad: [f64; 2],
    /// Row spacing, m. Default [0.70, 0.82].
    pub row_spacing_m: [f64; 2],
    /// Row curvature, 1/m. Default [−0.02, 0.02].
    pub row_curvature_per_m: [f64; 2],
    /// Obstacle diameter, m (drawn per obstacle by the field). Default [0.05, 0.15].
    pub obstacle_diameter_m: [f64; 2],
    /// Obstacles' largest offset from a corridor's centre line, m. Default 0.25.
    pub obstacle_lateral_offset_m: f64,
    // The robot's dynamics: each range is drawn per episode unless the base twin gives the
    // parameter an `uncertainty` interval (a calibrated twin from `--twin`: one robot), which
    // is drawn instead. `null` keeps the base twin's value.
    /// The robot's yaw-rate gain (`omega_gain.gain`: achieved over commanded yaw rate).
    /// Default none; [`wide`](Self::wide) [0.2, 1.0]: what sysid returns across robots and
    /// grounds (0.23–0.53 on the project's MuJoCo terrains, 0.45 on another simulator's grass).
    pub yaw_gain: Option<[f64; 2]>,
    /// The robot's forward-speed gain, multiplying the `v_efficiency` draw into
    /// `wheel_slip.v_efficiency`. Default none; wide [0.7, 1.05].
    pub speed_gain: Option<[f64; 2]>,
    /// First-order lag time constants τ_v and τ_ω (`first_order_lag`), each drawn, s; a draw
    /// below half the twin's step is no lag. Default none; wide [0, 0.15].
    pub lag_tau_s: Option<[f64; 2]>,
    /// Transport delay of the command (`transport_delay.delay_s`), s. Default none; wide [0, 0.15].
    pub transport_delay_s: Option<[f64; 2]>,
    /// Left/right wheel-speed asymmetry ε (the right wheels at 1 + ε of the left ones'
    /// speed): a yaw-rate offset ε·v / track (`lr_asymmetry`, track [`TRACK_WIDTH_M`]).
    /// Default none; wide [−0.08, 0.08].
    pub lr_asymmetry: Option<[f64; 2]>,
    /// Constant yaw-rate bias (`yaw_bias.bias_rad_s`), rad/s, + = pulls left. Default
    /// none; wide [−0.05, 0.05].
    pub yaw_bias_rad_s: Option<[f64; 2]>,
    /// Side slope, degrees: a constant world force m·g·sin(slope) along a direction drawn
    /// uniformly, added to `force_x_n` / `force_y_n` (m: `external_force.mass_kg`). Default
    /// none; wide [0, 8].
    pub side_slope_deg: Option<[f64; 2]>,
    /// Waypoint task: the distance within which a waypoint counts as reached, m. Default
    /// [0.3, 0.3] (the waypoint node's default `tolerance_m`). Drawn down to 0.1 the policy
    /// learns to drive through a waypoint rather than past its edge, which a node run with a
    /// tight `tolerance_m` (close waypoints, the critical configuration) needs; the policy
    /// does not see the draw.
    pub waypoint_tolerance_m: [f64; 2],
    /// Under-canopy: the spawn's largest offset across the corridor from its centre line, m.
    /// Default 0.08.
    pub spawn_lateral_m: f64,
    /// Under-canopy: the spawn's largest heading off the rows, rad. Default 0.15: the bundled
    /// models' training spawns. Real scans are often turned further (half of the labelled
    /// `train1` scans beyond 0.15 rad), and a policy steers from its spawns' range only.
    pub spawn_heading_rad: f64,
}

/// Track width the left/right asymmetry's yaw-rate offset is computed with, m (the
/// TerraSentia's wheel centres; its chassis is about 0.35 m wide).
pub const TRACK_WIDTH_M: f64 = 0.3;

impl Default for EpisodeRandomization {
    // The row heading's ±3.14, not ±π: what the bundled models were trained and are evaluated
    // with.
    #[allow(clippy::approx_constant)]
    fn default() -> Self {
        Self {
            v_efficiency: [0.85, 1.0],
            omega_efficiency: [0.8, 1.0],
            force_x_n: [-3.0, 3.0],
            force_y_n: [-3.0, 3.0],
            impulse_probability: 0.01,
            impulse_yaw_rate_rad_s: [-0.5, 0.5],
            lidar_noise_std_m: 0.02,
            lidar_dropout: 0.05,
            field_offset_m: [-2.0, 2.0],
            row_heading_rad: [-3.14, 3.14],
            row_spacing_m: [0.70, 0.82],
            row_curvature_per_m: [-0.02, 0.02],
            obstacle_diameter_m: [0.05, 0.15],
            obstacle_lateral_offset_m: 0.25,
            yaw_gain: None,
            speed_gain: None,
            lag_tau_s: None,
            transport_delay_s: None,
            lr_asymmetry: None,
            yaw_bias_rad_s: None,
            side_slope_deg: None,
            waypoint_tolerance_m: [WAYPOINT_TOLERANCE_M; 2],
            spawn_lateral_m: 0.08,
            spawn_heading_rad: 0.15,
        }
    }
}

impl EpisodeRandomization {
    /// The defaults with the robot's dynamics drawn over the robots sysid can return
    /// (`train/params/stage2_task_wide.yaml`): yaw gain 0.2–1.0, speed gain 0.7–1.05, lags and
    /// a transport delay of 0–0.15 s, ±8 % left/right asymmetry, a ±0.05 rad/s yaw bias and a
    /// side slope up to 8°; waypoint tolerances from 0.1 m up.
    pub fn wide() -> Self {
        Self {
            yaw_gain: Some([0.2, 1.0]),
            speed_gain: Some([0.7, 1.05]),
            lag_tau_s: Some([0.0, 0.15]),
            transport_delay_s: Some([0.0, 0.15]),
            lr_asymmetry: Some([-0.08, 0.08]),
            yaw_bias_rad_s: Some([-0.05, 0.05]),
            side_slope_deg: Some([0.0, 8.0]),
            waypoint_tolerance_m: [0.1, WAYPOINT_TOLERANCE_M],
            ..Self::default()
        }
    }
}

/// A uniform draw from `[lo, hi]`; `lo` itself, without a draw, when the range is one value.
pub(crate) fn draw(rng: &mut Pcg64, [lo, hi]: [f64; 2]) -> f64 {
    if lo < hi {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Checks each `(name, [lo, hi], min, max)`: finite, `min <= lo <= hi <= max`; the error names
/// the first that is not.
fn check_ranges(ranges: &[(&str, [f64; 2], f64, f64)]) -> Result<(), SettingsError> {
    for &(name, [lo, hi], min, max) in ranges {
        if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
            return Err(SettingsError::new(
                name,
                format!("must be [min, max] with {min} <= min <= max <= {max}, found [{lo}, {hi}]"),
            ));
        }
    }
    Ok(())
}

/// Checks each `(name, value, min, max)`: finite and within `[min, max]`.
fn check_scalars(values: &[(&str, f64, f64, f64)]) -> Result<(), SettingsError> {
    for &(name, v, min, max) in values {
        if !(v.is_finite() && (min..=max).contains(&v)) {
            return Err(SettingsError::new(
                name,
                format!("must be in [{min}, {max}], found {v}"),
            ));
        }
    }
    Ok(())
}

impl EpisodeRandomization {
    /// Checks every range; the error names the first bad field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let pi = std::f64::consts::PI;
        let ranges = [
            ("v_efficiency", self.v_efficiency, 0.0, 2.0),
            ("omega_efficiency", self.omega_efficiency, 0.0, 2.0),
            ("force_x_n", self.force_x_n, -1e3, 1e3),
            ("force_y_n", self.force_y_n, -1e3, 1e3),
            (
                "impulse_yaw_rate_rad_s",
                self.impulse_yaw_rate_rad_s,
                -10.0,
                10.0,
            ),
            ("field_offset_m", self.field_offset_m, -1e3, 1e3),
            ("row_heading_rad", self.row_heading_rad, -pi, pi),
            ("row_spacing_m", self.row_spacing_m, 0.4, 3.0),
            ("row_curvature_per_m", self.row_curvature_per_m, -1.0, 1.0),
            ("obstacle_diameter_m", self.obstacle_diameter_m, 0.0, 1.0),
            ("waypoint_tolerance_m", self.waypoint_tolerance_m, 0.02, 2.0),
        ];
        check_ranges(&ranges)?;
        let robot = [
            ("yaw_gain", self.yaw_gain, 0.05, 2.0),
            ("speed_gain", self.speed_gain, 0.1, 1.5),
            ("lag_tau_s", self.lag_tau_s, 0.0, 1.0),
            ("transport_delay_s", self.transport_delay_s, 0.0, 1.0),
            ("lr_asymmetry", self.lr_asymmetry, -0.5, 0.5),
            ("yaw_bias_rad_s", self.yaw_bias_rad_s, -1.0, 1.0),
            ("side_slope_deg", self.side_slope_deg, 0.0, 30.0),
        ];
        let set: Vec<_> = robot
            .iter()
            .filter_map(|&(n, r, lo, hi)| r.map(|r| (n, r, lo, hi)))
            .collect();
        check_ranges(&set)?;
        check_scalars(&[
            ("impulse_probability", self.impulse_probability, 0.0, 1.0),
            ("lidar_noise_std_m", self.lidar_noise_std_m, 0.0, 1.0),
            ("lidar_dropout", self.lidar_dropout, 0.0, 0.99),
            (
                "obstacle_lateral_offset_m",
                self.obstacle_lateral_offset_m,
                0.0,
                1.0,
            ),
            ("spawn_lateral_m", self.spawn_lateral_m, 0.001, 1.0),
            ("spawn_heading_rad", self.spawn_heading_rad, 0.001, 1.5),
        ])
    }
}

/// A Stage II task's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskSettings {
    /// Reward weights.
    pub rewards: RewardWeights,
    /// Domain randomization per episode.
    pub randomization: EpisodeRandomization,
    /// Obstacles per under-canopy field. Default 0.
    pub obstacles: u32,
    /// Row length of the grid tasks' fields, m. Default 6.
    pub row_length_m: f64,
}

impl Default for TaskSettings {
    fn default() -> Self {
        Self {
            rewards: RewardWeights::default(),
            randomization: EpisodeRandomization::default(),
            obstacles: 0,
            row_length_m: 6.0,
        }
    }
}

impl TaskSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        self.rewards.validate().map_err(|e| e.within("rewards"))?;
        self.randomization
            .validate()
            .map_err(|e| e.within("randomization"))?;
        if !(self.row_length_m.is_finite() && (1.0..=200.0).contains(&self.row_length_m)) {
            return Err(SettingsError::new(
                "row_length_m",
                format!("must be in [1, 200] m, found {}", self.row_length_m),
            ));
        }
        Ok(())
    }

    /// Parses a task params file (YAML, every key optional) and checks it.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let s: Self = serde_norway::from_str(text)?;
        s.validate()?;
        Ok(s)
    }

    /// The settings of `--task-params FILE`, or the defaults without one.
    pub fn load_or_default(path: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("task params {}", path.display()))
    }
}

/// The task settings on the command line, shared by `stage2` and `eval`: a params file and
/// the flags that override it.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct TaskSettingsArgs {
    /// Task params file: reward weights, domain randomization, field size
    /// (`tasks::TaskSettings`; the defaults, which the bundled models were trained and are
    /// evaluated with: `train/params/stage2_task.yaml`).
    #[arg(long)]
    pub task_params: Option<std::path::PathBuf>,
    /// Obstacles per under-canopy field (overrides the task params' `obstacles`).
    #[arg(long)]
    pub obstacles: Option<u32>,
    /// Row length of the grid tasks, m (overrides the task params' `row_length_m`).
    #[arg(long)]
    pub row_length_m: Option<f64>,
    /// Threads stepping the environments (default 1: the networks' passes, not the
    /// environments, take a Stage II iteration's time); the rollouts do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

impl TaskSettingsArgs {
    /// The params file (or the defaults) with the flags' overrides, not yet validated.
    pub fn settings(&self) -> anyhow::Result<TaskSettings> {
        let mut s = TaskSettings::load_or_default(self.task_params.as_deref())?;
        if let Some(n) = self.obstacles {
            s.obstacles = n;
        }
        if let Some(l) = self.row_length_m {
            s.row_length_m = l;
        }
        Ok(s)
    }

    /// Threads stepping the environments.
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(super::default_threads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wide_file_spans_the_robots_sysid_returns() {
        let wide = include_str!("../../params/stage2_task_wide.yaml");
        let s = TaskSettings::parse(wide).expect("train/params/stage2_task_wide.yaml");
        assert_eq!(
            s,
            TaskSettings {
                randomization: EpisodeRandomization::wide(),
                ..TaskSettings::default()
            }
        );
        let r = &s.randomization;
        assert_eq!(r.yaw_gain, Some([0.2, 1.0]));
        assert_eq!(r.side_slope_deg, Some([0.0, 8.0]));
        let e = format!(
            "{:#}",
            TaskSettings::parse("randomization:\n  yaw_gain: [0.0, 1.0]\n").expect_err("gain 0")
        );
        assert!(e.contains("yaw_gain"), "{e}");
    }

    #[test]
    fn the_package_file_is_the_default_and_bad_files_say_why() {
        let shipped = include_str!("../../params/stage2_task.yaml");
        assert_eq!(
            TaskSettings::parse(shipped).expect("train/params/stage2_task.yaml"),
            TaskSettings::default()
        );
        let p = TaskSettings::parse(
            "rewards:\n  reversing: -0.01\nrandomization:\n  lidar_dropout: 0.1\n",
        )
        .expect("partial file");
        assert_eq!(p.rewards.reversing, -0.01);
        assert_eq!(p.randomization.lidar_dropout, 0.1);
        assert_eq!(p.randomization.v_efficiency, [0.85, 1.0]);
        for (text, says) in [
            ("rewardz: {}\n", "rewardz"),
            (
                "randomization:\n  row_spacing_m: [0.9, 0.8]\n",
                "row_spacing_m",
            ),
            ("randomization:\n  lidar_dropout: 1.5\n", "lidar_dropout"),
            ("row_length_m: 0\n", "row_length_m"),
        ] {
            let e = format!("{:#}", TaskSettings::parse(text).expect_err(text));
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
