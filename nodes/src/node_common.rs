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

    /// A node's last words: the zero command ([`Self::publish_zero`]) and the log line saying so.
    pub fn stop(&self, ros: &RosNode, node_name: &str) -> Result<()> {
        self.publish_zero(ros)?;
        ros.log(
            LogLevel::Info,
            &format!("{node_name}: stopped, zero command sent"),
        );
        Ok(())
    }

    /// The shutdown sequence: a zero command, three times (a best-effort bridge may drop one);
    /// an error only when none of them could be sent.
    pub fn publish_zero(&self, ros: &RosNode) -> Result<()> {
        let mut last_error = None;
        let mut sent = 0;
        for _ in 0..3 {
            match self.publish(VelocityCommand::ZERO, ros.now_ns()) {
                Ok(()) => sent += 1,
                Err(e) => last_error = Some(e),
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        match last_error {
            Some(e) if sent == 0 => Err(e.context("no zero command could be sent at shutdown")),
            Some(e) => {
                ros.log(
                    LogLevel::Warn,
                    &format!("{sent} of 3 zero commands sent: {e}"),
                );
                Ok(())
            }
            None => Ok(()),
        }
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

/// Logs each distinct message at most once a second while it repeats (the same error at
/// 10 Hz would flood `/rosout`), saying how many repeats it held back.
#[derive(Debug, Default)]
pub struct ThrottledLog {
    /// Message → (when last logged, repeats held back since).
    seen: std::collections::HashMap<String, (u64, u64)>,
}

impl ThrottledLog {
    /// Logs `msg` as an error, throttled.
    pub fn error(&mut self, ros: &RosNode, msg: String, now_ns: u64) {
        self.log(ros, LogLevel::Error, msg.clone(), msg, now_ns);
    }

    /// Logs `msg` as a warning, throttled.
    pub fn warn(&mut self, ros: &RosNode, msg: String, now_ns: u64) {
        self.log(ros, LogLevel::Warn, msg.clone(), msg, now_ns);
    }

    /// Logs `msg` as a warning, throttled as one message with every other of the same `key`
    /// (a reason whose text carries a changing number, such as an input's age).
    pub fn warn_as(&mut self, ros: &RosNode, key: &str, msg: String, now_ns: u64) {
        self.log(ros, LogLevel::Warn, key.to_owned(), msg, now_ns);
    }

    fn log(&mut self, ros: &RosNode, level: LogLevel, key: String, msg: String, now_ns: u64) {
        const PERIOD_NS: u64 = 1_000_000_000;
        if let Some(text) = self.admit(key, msg, now_ns, PERIOD_NS) {
            ros.log(level, &text);
        }
    }

    /// The text to log for `msg` (throttled by `key`) at `now_ns`, or `None` while throttled.
    fn admit(&mut self, key: String, msg: String, now_ns: u64, period_ns: u64) -> Option<String> {
        // Forget what has not repeated for a while, so the map stays small.
        self.seen
            .retain(|_, (t, _)| now_ns.saturating_sub(*t) < 10 * period_ns);
        match self.seen.get_mut(&key) {
            Some((t, held)) if now_ns.saturating_sub(*t) < period_ns => {
                *held += 1;
                None
            }
            Some((t, held)) => {
                let text = if *held > 0 {
                    format!(
                        "{msg} (and {held} times more in the last {:.1} s)",
                        (now_ns - *t) as f64 * 1e-9
                    )
                } else {
                    msg.clone()
                };
                *t = now_ns;
                *held = 0;
                Some(text)
            }
            None => {
                self.seen.insert(key, (now_ns, 0));
                Some(msg)
            }
        }
    }
}

/// How long a node's loop waits for input at `now_ns`: until its next tick (`None`: no tick
/// pending, as while the node is not active), at most 50 ms, so the lifecycle and parameter
/// requests are answered between waits.
pub fn input_wait(next_tick_ns: Option<u64>, now_ns: u64) -> std::time::Duration {
    let to_tick = next_tick_ns.map_or(u64::MAX, |next| next.saturating_sub(now_ns));
    std::time::Duration::from_nanos(to_tick.min(50_000_000))
}

/// The timer's next tick after one at `next_ns`, handled at `now_ns`: one period on, or one
/// period after now when the node fell behind (suspended, overloaded), skipping the missed
/// ticks rather than bursting.
pub fn next_tick_ns(next_ns: u64, now_ns: u64, period_ns: u64) -> u64 {
    let next = next_ns + period_ns;
    if next <= now_ns {
        now_ns + period_ns
    } else {
        next
    }
}

#[cfg(test)]
mod tests {
    use super::ThrottledLog;

    #[test]
    fn a_repeating_message_is_logged_once_a_second_with_its_count() {
        let mut log = ThrottledLog::default();
        let s = 1_000_000_000;
        let mut admit = |m: &str, t| log.admit(m.into(), m.into(), t, s);
        assert_eq!(admit("a", 0).as_deref(), Some("a"));
        assert_eq!(admit("b", 1).as_deref(), Some("b"), "another message");
        for k in 1..10 {
            assert_eq!(admit("a", k * s / 10), None);
        }
        let text = admit("a", s).expect("a second later");
        assert!(text.contains("9 times more"), "{text}");
    }

    #[test]
    fn messages_of_one_key_are_throttled_together() {
        let mut log = ThrottledLog::default();
        let s = 1_000_000_000;
        assert!(log
            .admit("zeroed".into(), "imu is stale (0.106 s old)".into(), 0, s)
            .is_some());
        assert!(log
            .admit("zeroed".into(), "imu is stale (0.113 s old)".into(), 1, s)
            .is_none());
    }
}
