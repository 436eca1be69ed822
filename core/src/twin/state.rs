//! The twin's state, input and the intermediate quantities effects act on.
use serde::{Deserialize, Serialize};

/// Full planar state: world pose and the body's actual velocities.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TwinState {
    /// World x of base_link, m.
    pub x_m: f64,
    /// World y of base_link, m.
    pub y_m: f64,
    /// Heading, rad (not wrapped: a continuous integral of the yaw rate).
    pub theta_rad: f64,
    /// Actual forward speed, m/s.
    pub v_m_s: f64,
    /// Actual yaw rate, rad/s.
    pub omega_rad_s: f64,
}

impl TwinState {
    /// Standing still at `pose` (a spawn, or a robot put back by hand).
    pub fn at_rest(pose: crate::world::Pose2) -> Self {
        Self {
            x_m: pose.x_m,
            y_m: pose.y_m,
            theta_rad: pose.theta_rad,
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        }
    }
}

impl From<&TwinState> for crate::expert::RobotState {
    /// What an expert driving the twin sees: its true pose and body velocities.
    fn from(s: &TwinState) -> Self {
        Self {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
            v_m_s: s.v_m_s,
            omega_rad_s: s.omega_rad_s,
        }
    }
}

/// A command (v, ω) as sent on `/cmd_vel`, or an actuator target after the command stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TwinInput {
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Yaw rate, rad/s.
    pub omega_rad_s: f64,
}

impl TwinInput {
    /// The command `(v_m_s, omega_rad_s)`.
    pub const fn new(v_m_s: f64, omega_rad_s: f64) -> Self {
        Self { v_m_s, omega_rad_s }
    }
}

/// Time derivative of the velocity states.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rate {
    /// dv/dt, m/s².
    pub dv_m_s2: f64,
    /// dω/dt, rad/s².
    pub domega_rad_s2: f64,
}

/// The body-frame velocity that moves the pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyVelocity {
    /// Forward, m/s.
    pub vx_m_s: f64,
    /// Leftward (lateral slip), m/s.
    pub vy_m_s: f64,
    /// Yaw rate, rad/s.
    pub omega_rad_s: f64,
}
