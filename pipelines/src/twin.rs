//! The `twin` node's step: the digital twin as a stand-in robot. `/cmd_vel` in, one fixed
//! [`STEP_S`] step of the twin per tick, the odometry and IMU of the new state out, stamped
//! with the tick time.
//!
//! A command older than [`CMD_TIMEOUT_NS`] at a tick counts as zero, as a real base's watchdog
//! would; a command with a non-finite component is ignored (the last good one stays). Each
//! tick also says what it rested on ([`TwinStatus`]: the tick's time and index, and the
//! command's receive and source times), which the node publishes on `/phantom/twin/status`
//! so a replay of a recording can hand each tick the very command the live twin had, received
//! when the twin received it (the recorder's receive times differ by its own latency).
use phantom_core::settings_error::SettingsError;
use phantom_core::twin::{Twin, TwinInput, TwinParams};
use phantom_msgs::{Imu, Odometry, Twist};
use serde::{Deserialize, Serialize};

/// The twin's step, s (50 Hz).
pub const STEP_S: f64 = 0.02;
/// A command this old at a tick counts as zero, ns.
pub const CMD_TIMEOUT_NS: u64 = 500_000_000;

/// What one tick rested on: what the node publishes on `/phantom/twin/status`, one JSON
/// object per tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwinStatus {
    /// Tick time, ns (the odometry's and IMU's stamp).
    pub t_ns: u64,
    /// The tick's index since the twin was built (0: the first step from the origin).
    pub tick: u64,
    /// The command the step applied (v m/s, ω rad/s): zero when none or timed out.
    pub cmd: [f64; 2],
    /// When the node received the latest command, ns (`None`: none yet).
    pub cmd_recv_ns: Option<u64>,
    /// That command's source timestamp (the publisher's), ns, which names it in a recording.
    pub cmd_source_ns: Option<u64>,
    /// The command was older than [`CMD_TIMEOUT_NS`], so the step applied zero.
    pub timed_out: bool,
}

impl TwinStatus {
    /// The status as the JSON object the node publishes.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// A published status back (`None` when `text` is not one).
    pub fn parse(text: &str) -> Option<Self> {
        serde_json::from_str(text).ok()
    }
}

/// One tick's outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinTick {
    /// Odometry (odom → base_link) of the new state.
    pub odom: Odometry,
    /// The IMU of the new state.
    pub imu: Imu,
    /// What the tick rested on.
    pub status: TwinStatus,
}

/// The latest command the twin took.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Latest {
    cmd: TwinInput,
    recv_ns: u64,
    source_ns: Option<u64>,
}

/// The twin node's pipeline: the twin, the latest command and the tick count.
#[derive(Debug, Clone)]
pub struct TwinPipeline {
    twin: Twin,
    latest: Option<Latest>,
    ticks: u64,
}

impl TwinPipeline {
    /// A twin at rest at the origin with the effects of `params`, no command yet.
    pub fn new(params: &TwinParams) -> Result<Self, SettingsError> {
        Ok(Self {
            twin: Twin::new(params)?,
            latest: None,
            ticks: 0,
        })
    }

    /// The twin.
    pub fn twin(&self) -> &Twin {
        &self.twin
    }

    /// A command received at `recv_ns`, published at `source_ns` (the DDS source timestamp,
    /// when the sample has one). Whether it was taken: one with a non-finite speed or yaw rate
    /// is ignored.
    pub fn on_cmd(&mut self, cmd: &Twist, recv_ns: u64, source_ns: Option<u64>) -> bool {
        let (v, omega) = (cmd.linear.x, cmd.angular.z);
        if !(v.is_finite() && omega.is_finite()) {
            return false;
        }
        self.latest = Some(Latest {
            cmd: TwinInput::new(v, omega),
            recv_ns,
            source_ns,
        });
        true
    }

    /// The latest command's receive and source times (`None`: none yet).
    pub fn latest_cmd_times(&self) -> Option<(u64, Option<u64>)> {
        self.latest.map(|l| (l.recv_ns, l.source_ns))
    }

    /// One step of [`STEP_S`] at `now_ns` with the latest command (zero if none, or if it is
    /// older than [`CMD_TIMEOUT_NS`]).
    pub fn tick(&mut self, now_ns: u64) -> TwinTick {
        let timed_out = self
            .latest
            .is_some_and(|l| now_ns.saturating_sub(l.recv_ns) > CMD_TIMEOUT_NS);
        let input = match self.latest {
            Some(l) if !timed_out => l.cmd,
            _ => TwinInput::default(),
        };
        let s = self.twin.step(input, STEP_S);
        let status = TwinStatus {
            t_ns: now_ns,
            tick: self.ticks,
            cmd: [input.v_m_s, input.omega_rad_s],
            cmd_recv_ns: self.latest.map(|l| l.recv_ns),
            cmd_source_ns: self.latest.and_then(|l| l.source_ns),
            timed_out,
        };
        self.ticks += 1;
        TwinTick {
            odom: crate::sensors::odometry(&s, now_ns),
            imu: crate::sensors::imu(&s, now_ns),
            status,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline() -> TwinPipeline {
        TwinPipeline::new(&TwinParams::default()).expect("default twin")
    }

    #[test]
    fn a_command_drives_until_it_times_out() {
        let mut p = pipeline();
        assert!(p.on_cmd(&Twist::planar(0.5, 0.1), 1_000, Some(900)));
        let first = p.tick(20_000_000);
        assert_eq!(first.status.cmd, [0.5, 0.1]);
        assert_eq!(first.status.tick, 0);
        assert_eq!(first.status.cmd_source_ns, Some(900));
        assert!(first.odom.twist.twist.linear.x > 0.0);
        let late = p.tick(1_000 + CMD_TIMEOUT_NS + 1);
        assert!(late.status.timed_out);
        assert_eq!(late.status.cmd, [0.0, 0.0]);
        assert_eq!(late.status.tick, 1);
    }

    #[test]
    fn a_non_finite_command_is_ignored() {
        let mut p = pipeline();
        assert!(p.on_cmd(&Twist::planar(0.3, 0.0), 5, None));
        assert!(!p.on_cmd(&Twist::planar(f64::NAN, 0.0), 6, None));
        assert_eq!(p.latest_cmd_times(), Some((5, None)));
        assert_eq!(p.tick(10).status.cmd, [0.3, 0.0]);
    }

    #[test]
    fn the_same_commands_at_the_same_times_give_the_same_odometry_bits() {
        let run = || {
            let mut p = pipeline();
            let mut out = Vec::new();
            for k in 0..200u64 {
                let t = k * 20_000_000;
                if k % 7 == 0 {
                    p.on_cmd(&Twist::planar(0.01 * k as f64, -0.3), t, Some(t));
                }
                out.push(p.tick(t + 1));
            }
            out
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn the_status_reads_back() {
        let mut p = pipeline();
        p.on_cmd(&Twist::planar(0.2, 0.0), 3, Some(2));
        let s = p.tick(4).status;
        assert_eq!(TwinStatus::parse(&s.to_json()), Some(s));
        assert_eq!(TwinStatus::parse("{}"), None);
    }
}
