//! What every command-publishing node shares: the cmd_vel publisher (Twist or TwistStamped),
//! the SIGINT/SIGTERM flag and throttled error logging.
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{anyhow, Context as _, Result};
use phantom_core::safety::VelocityCommand;
use phantom_msgs::{Header, Time, Twist, TwistStamped};
use ros2_client::ros2::LogLevel;
use ros2_client::Publisher;

use crate::dds::{reliable_qos, RosNode};

/// `/cmd_vel` as Twist, or as TwistStamped (`stamped_cmd_vel: true`).
#[allow(missing_debug_implementations)] // ros2_client::Publisher is not Debug
pub enum CmdVelPublisher {
    /// geometry_msgs/Twist.
    Twist(Publisher<Twist>),
    /// geometry_msgs/TwistStamped in `frame`.
    Stamped(Publisher<TwistStamped>, String),
}

impl CmdVelPublisher {
    /// Creates the publisher on `name` (already remapped), reliable, depth 10.
    pub fn new(ros: &mut RosNode, name: &str, stamped: bool, frame: &str) -> Result<Self> {
        let qos = reliable_qos(10);
        Ok(if stamped {
            Self::Stamped(ros.publisher::<TwistStamped>(name, &qos)?, frame.to_owned())
        } else {
            Self::Twist(ros.publisher::<Twist>(name, &qos)?)
        })
    }

    /// The message type's short name, for logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Twist(_) => "Twist",
            Self::Stamped(..) => "TwistStamped",
        }
    }

    /// Publishes (v, ω) stamped `now_ns`.
    pub fn publish(&self, cmd: VelocityCommand, now_ns: u64) -> Result<()> {
        let twist = Twist::planar(cmd.v_m_s, cmd.omega_rad_s);
        match self {
            Self::Twist(p) => p
                .publish(twist)
                .map_err(|e| anyhow!("publishing cmd_vel: {e:?}")),
            Self::Stamped(p, frame) => {
                let header = Header {
                    stamp: Time::from_nanos(now_ns),
                    frame_id: frame.clone(),
                };
                p.publish(TwistStamped { header, twist })
                    .map_err(|e| anyhow!("publishing cmd_vel: {e:?}"))
            }
        }
    }

    /// The shutdown sequence: a zero command, three times (a best-effort bridge may drop one).
    pub fn publish_zero(&self, ros: &RosNode) -> Result<()> {
        for _ in 0..3 {
            self.publish(VelocityCommand::ZERO, ros.now_ns())?;
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        Ok(())
    }
}

/// Finds `model_dir` (a path, or a folder under `share/phantom/models`) and loads its
/// `encoder.onnx` + `decoder.onnx` against what the node expects of them; returns the policy
/// and the folder it came from.
pub fn load_policy(
    model_dir: &str,
    config: &phantom_policy::PolicyConfig,
) -> Result<(phantom_policy::Policy, std::path::PathBuf)> {
    let dir = find_model_dir(model_dir)?;
    let policy =
        phantom_policy::Policy::load(&dir.join("encoder.onnx"), &dir.join("decoder.onnx"), config)
            .with_context(|| format!("loading the models in {}", dir.display()))?;
    Ok((policy, dir))
}

/// The folder `model_dir` names: a path, or a folder under `share/phantom/models`.
pub fn find_model_dir(model_dir: &str) -> Result<std::path::PathBuf> {
    crate::install_layout::resolve(model_dir, "models").ok_or_else(|| {
        anyhow!(
            "model_dir {model_dir:?} not found (searched {:?})",
            crate::install_layout::share_dirs()
        )
    })
}

/// A flag set by SIGINT or SIGTERM.
pub fn shutdown_flag() -> Result<Arc<AtomicBool>> {
    let term = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&term))
            .context("installing signal handlers")?;
    }
    Ok(term)
}

/// Logs an error at most once a second while it repeats (the same error at 10 Hz would flood
/// `/rosout`).
#[derive(Debug, Default)]
pub struct ThrottledLog {
    last: Option<(String, u64)>,
}

impl ThrottledLog {
    /// Logs `msg` unless it was the last message and less than a second ago.
    pub fn error(&mut self, ros: &RosNode, msg: String, now_ns: u64) {
        let repeat = matches!(&self.last, Some((m, t)) if *m == msg && now_ns < t + 1_000_000_000);
        if !repeat {
            ros.log(LogLevel::Error, &msg);
            self.last = Some((msg, now_ns));
        }
    }
}
