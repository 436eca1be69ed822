//! QoS profiles as rosbag2 (Jazzy, metadata version 9) writes them.
//!
//! Channel metadata `offered_qos_profiles` is `YAML::Dump` of a sequence of profiles, the same
//! block that `serialized_metadata` nests under each topic. What `ros2 bag record` records is the
//! publisher's *offered* QoS as seen through discovery: the history policy is not part of
//! discovery, so it reads `unknown` with depth 0, and unset durations are rmw's "infinite"
//! (9223372036 s 854775807 ns).

/// rmw's infinite duration, as seconds and nanoseconds.
pub const INFINITE: QosDuration = QosDuration {
    sec: 9_223_372_036,
    nsec: 854_775_807,
};

/// A duration as rosbag2 serializes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QosDuration {
    /// Whole seconds.
    pub sec: i64,
    /// Nanoseconds.
    pub nsec: u64,
}

/// One offered QoS profile. Policy values are rmw's strings (`reliable`, `best_effort`, ...).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QosProfile {
    /// `keep_last`, `keep_all`, `system_default` or `unknown` (what discovery reports).
    pub history: String,
    /// History depth (0 when unknown).
    pub depth: u32,
    /// `reliable`, `best_effort` or `system_default`.
    pub reliability: String,
    /// `volatile`, `transient_local` or `system_default`.
    pub durability: String,
    /// Deadline period.
    pub deadline: QosDuration,
    /// Lifespan.
    pub lifespan: QosDuration,
    /// `automatic` or `manual_by_topic`.
    pub liveliness: String,
    /// Liveliness lease duration.
    pub liveliness_lease_duration: QosDuration,
    /// rmw flag, false for every ordinary topic.
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosProfile {
    /// A reliable, volatile publisher (rclcpp's default), as discovery reports it.
    fn default() -> Self {
        Self::reliable()
    }
}

impl QosProfile {
    /// A reliable, volatile publisher (odometry, commands, most topics).
    pub fn reliable() -> Self {
        Self {
            history: "unknown".into(),
            depth: 0,
            reliability: "reliable".into(),
            durability: "volatile".into(),
            deadline: INFINITE,
            lifespan: INFINITE,
            liveliness: "automatic".into(),
            liveliness_lease_duration: INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }

    /// A best-effort, volatile sensor publisher (`rclcpp::SensorDataQoS`: lidar, IMU).
    pub fn sensor_data() -> Self {
        Self {
            reliability: "best_effort".into(),
            ..Self::reliable()
        }
    }

    /// Writes this profile as one YAML sequence item, every line prefixed with `indent`.
    fn write_item(&self, indent: &str, out: &mut String) {
        let d = |name: &str, v: QosDuration, out: &mut String| {
            out.push_str(&format!(
                "{indent}  {name}:\n{indent}    sec: {}\n{indent}    nsec: {}\n",
                v.sec, v.nsec
            ));
        };
        out.push_str(&format!("{indent}- history: {}\n", self.history));
        out.push_str(&format!("{indent}  depth: {}\n", self.depth));
        out.push_str(&format!("{indent}  reliability: {}\n", self.reliability));
        out.push_str(&format!("{indent}  durability: {}\n", self.durability));
        d("deadline", self.deadline, out);
        d("lifespan", self.lifespan, out);
        out.push_str(&format!("{indent}  liveliness: {}\n", self.liveliness));
        d(
            "liveliness_lease_duration",
            self.liveliness_lease_duration,
            out,
        );
        out.push_str(&format!(
            "{indent}  avoid_ros_namespace_conventions: {}\n",
            self.avoid_ros_namespace_conventions
        ));
    }
}

/// `YAML::Dump` of a profile list, as stored in channel metadata (`offered_qos_profiles`).
///
/// yaml-cpp's `Dump` ends without a newline; an empty list is `[]`.
pub fn to_channel_yaml(profiles: &[QosProfile]) -> String {
    let mut out = block(profiles, "");
    while out.ends_with('\n') {
        out.pop();
    }
    out
}

/// The list as a block nested at `indent` (inside `serialized_metadata`), newline-terminated.
fn block(profiles: &[QosProfile], indent: &str) -> String {
    let mut out = String::new();
    for p in profiles {
        p.write_item(indent, &mut out);
    }
    if profiles.is_empty() {
        out.push_str("[]\n");
    }
    out
}

/// The first value of `key` in a QoS YAML text (for display: `reliability`, `durability`).
///
/// Reads either rosbag2 spelling: Jazzy's strings or the integers older distros wrote.
pub fn first_value<'a>(yaml: &'a str, key: &str) -> Option<&'a str> {
    yaml.lines().find_map(|line| {
        let line = line.trim_start().trim_start_matches("- ");
        let rest = line.strip_prefix(key)?.strip_prefix(':')?;
        Some(rest.trim())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_yaml_matches_rosbag2_layout() {
        let y = to_channel_yaml(&[QosProfile::sensor_data()]);
        assert!(y.starts_with("- history: unknown\n  depth: 0\n  reliability: best_effort\n"));
        assert!(y.contains("  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"));
        assert!(y.ends_with("avoid_ros_namespace_conventions: false"));
        assert_eq!(first_value(&y, "reliability"), Some("best_effort"));
        assert_eq!(first_value(&y, "durability"), Some("volatile"));
        assert_eq!(
            first_value("- history: 3\n  reliability: 1", "reliability"),
            Some("1")
        );
        assert_eq!(to_channel_yaml(&[]), "[]");
    }
}
