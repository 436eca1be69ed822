//! `/diagnostics` (`diagnostic_msgs/DiagnosticArray`): what rqt_robot_monitor, Foxglove and
//! `ros2 topic echo /diagnostics` read. Each node publishes one status about itself once a
//! second, as ROS 2's diagnostic_updater does: its level (OK, WARN when it is holding the robot
//! still, ERROR when it cannot do its job), a one-line message saying why, and key/values —
//! input ages and rates, control rate, compute per cycle, safety and solver status.
use std::collections::BTreeMap;

use anyhow::Result;
use phantom_msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
use ros2_client::Publisher;

use crate::dds::{reliable_qos, RosNode};

/// How often a status goes out, ns.
const PERIOD_NS: u64 = 1_000_000_000;

/// The node's `/diagnostics` publisher and the counts it turns into rates.
#[allow(missing_debug_implementations)] // ros2_client::Publisher is not Debug
pub struct Diagnostics {
    /// `None`: a node that does not publish `/diagnostics` (the recorder).
    publisher: Option<Publisher<DiagnosticArray>>,
    name: String,
    next_ns: Option<u64>,
    since_ns: Option<u64>,
    counts: BTreeMap<&'static str, u64>,
    compute_ms_max: f64,
}

/// A status's level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Doing its job.
    Ok,
    /// Holding the robot still or degraded, with a reason.
    Warn,
    /// Cannot do its job.
    Error,
}

impl Level {
    fn byte(self) -> u8 {
        match self {
            Self::Ok => DiagnosticStatus::OK,
            Self::Warn => DiagnosticStatus::WARN,
            Self::Error => DiagnosticStatus::ERROR,
        }
    }
}

impl Diagnostics {
    /// A publisher on `/diagnostics` (remapped) for node `name`.
    pub fn new(ros: &mut RosNode, topic: &str, name: &str) -> Result<Self> {
        Ok(Self {
            publisher: Some(ros.publisher::<DiagnosticArray>(topic, &reliable_qos(10))?),
            ..Self::off(name)
        })
    }

    /// No `/diagnostics` (a status is never due).
    pub fn off(name: &str) -> Self {
        Self {
            publisher: None,
            name: name.to_owned(),
            next_ns: None,
            since_ns: None,
            counts: BTreeMap::new(),
            compute_ms_max: 0.0,
        }
    }

    /// One more `what` (a received input, a tick), for its rate.
    pub fn count(&mut self, what: &'static str) {
        *self.counts.entry(what).or_default() += 1;
    }

    /// A cycle's compute time, for the period's maximum.
    pub fn compute_ms(&mut self, ms: f64) {
        self.compute_ms_max = self.compute_ms_max.max(ms);
    }

    /// Whether a status is due at `now_ns` (the first one a period after start).
    pub fn due(&mut self, now_ns: u64) -> bool {
        if self.publisher.is_none() {
            return false;
        }
        let next = *self.next_ns.get_or_insert(now_ns + PERIOD_NS);
        self.since_ns.get_or_insert(now_ns);
        now_ns >= next
    }

    /// Publishes the status: `level`, `message`, `values`, and the rates of what was counted
    /// since the last one (`<what>_rate_hz`) and the period's largest compute time.
    pub fn publish(
        &mut self,
        now_ns: u64,
        level: Level,
        message: String,
        values: Vec<(String, String)>,
    ) {
        let elapsed_s = self
            .since_ns
            .map_or(0.0, |s| now_ns.saturating_sub(s) as f64 * 1e-9);
        let mut kv: Vec<KeyValue> = values
            .into_iter()
            .map(|(key, value)| KeyValue { key, value })
            .collect();
        for (what, n) in &self.counts {
            let rate = if elapsed_s > 0.0 {
                *n as f64 / elapsed_s
            } else {
                0.0
            };
            kv.push(KeyValue {
                key: format!("{what}_rate_hz"),
                value: format!("{rate:.1}"),
            });
        }
        if self.compute_ms_max > 0.0 {
            kv.push(KeyValue {
                key: "compute_ms_max".into(),
                value: format!("{:.3}", self.compute_ms_max),
            });
        }
        let msg = DiagnosticArray {
            header: Header {
                stamp: Time::from_nanos(now_ns),
                frame_id: String::new(),
            },
            status: vec![DiagnosticStatus {
                level: level.byte(),
                name: self.name.clone(),
                message,
                hardware_id: "phantom".into(),
                values: kv,
            }],
        };
        if let Some(p) = &self.publisher {
            let _ = p.publish(msg);
        }
        for n in self.counts.values_mut() {
            *n = 0;
        }
        self.compute_ms_max = 0.0;
        self.since_ns = Some(now_ns);
        self.next_ns = Some(now_ns + PERIOD_NS);
    }
}

/// `age` of an input, s, as text ("never" before the first).
pub fn age_text(age_ns: Option<i128>) -> String {
    age_ns.map_or_else(|| "never".to_owned(), |a| format!("{:.3}", a as f64 * 1e-9))
}
