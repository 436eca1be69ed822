//! The `rosbag2` metadata record: rosbag2's `metadata.yaml` content, as rosbag2 stores it in MCAP.
//!
//! rosbag2's MCAP plugin writes one Metadata record named `rosbag2` when it closes a file, whose
//! `serialized_metadata` is `YAML::Dump(convert<BagMetadata>::encode(...))`: the BagMetadata map
//! itself, *without* the `rosbag2_bagfile_information:` wrapper that the sidecar file has.
//! Version 9 (Jazzy) keys, in yaml-cpp's order: version, storage_identifier, duration,
//! starting_time, message_count, topics_with_message_count (QoS as a structured list),
//! compression_format, compression_mode, relative_file_paths, files, custom_data, ros_distro.

/// The record's name.
pub const RECORD_NAME: &str = "rosbag2";
/// The key holding the YAML.
pub const SERIALIZED_METADATA: &str = "serialized_metadata";
/// The key holding the distro.
pub const ROS_DISTRO_KEY: &str = "ROS_DISTRO";
/// The distro Phantom targets.
pub const ROS_DISTRO: &str = "jazzy";
/// rosbag2's metadata version for Jazzy.
pub const METADATA_VERSION: u32 = 9;

/// One topic's entry in `topics_with_message_count`.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicEntry {
    /// Topic name.
    pub name: String,
    /// ROS type name.
    pub type_name: String,
    /// `cdr`.
    pub serialization_format: String,
    /// Offered QoS profiles as the channel's `offered_qos_profiles` YAML (see [`qos`]).
    pub offered_qos_profiles: String,
    /// RIHS01 hash (empty when unknown).
    pub type_description_hash: String,
    /// Messages on this topic.
    pub message_count: u64,
}

/// One file's entry in `files`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileEntry {
    /// File name relative to the bag directory.
    pub path: String,
    /// First log time, ns.
    pub starting_time_ns: u64,
    /// Last minus first log time, ns.
    pub duration_ns: u64,
    /// Messages in the file.
    pub message_count: u64,
}

/// The content of `serialized_metadata`.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMetadata {
    /// First log time, ns.
    pub starting_time_ns: u64,
    /// Last minus first log time, ns.
    pub duration_ns: u64,
    /// All messages.
    pub message_count: u64,
    /// Per topic.
    pub topics: Vec<TopicEntry>,
    /// `relative_file_paths`.
    pub relative_file_paths: Vec<String>,
    /// `files`.
    pub files: Vec<FileEntry>,
}

impl BagMetadata {
    /// yaml-cpp's block output of this metadata (no trailing newline, as `YAML::Dump`).
    pub fn to_yaml(&self) -> String {
        let mut o = String::new();
        o.push_str(&format!("version: {METADATA_VERSION}\n"));
        o.push_str("storage_identifier: mcap\n");
        o.push_str(&format!("duration:\n  nanoseconds: {}\n", self.duration_ns));
        o.push_str(&format!(
            "starting_time:\n  nanoseconds_since_epoch: {}\n",
            self.starting_time_ns
        ));
        o.push_str(&format!("message_count: {}\n", self.message_count));
        o.push_str("topics_with_message_count:");
        if self.topics.is_empty() {
            o.push_str(" []\n");
        } else {
            o.push('\n');
        }
        for t in &self.topics {
            o.push_str("  - topic_metadata:\n");
            o.push_str(&format!("      name: {}\n", scalar(&t.name)));
            o.push_str(&format!("      type: {}\n", scalar(&t.type_name)));
            o.push_str(&format!(
                "      serialization_format: {}\n",
                scalar(&t.serialization_format)
            ));
            // The channel string is the same yaml-cpp sequence; nesting it is re-indenting it.
            let q = t.offered_qos_profiles.trim_end();
            if q.is_empty() || q == "[]" {
                o.push_str("      offered_qos_profiles: []\n");
            } else {
                o.push_str("      offered_qos_profiles:\n");
                for line in q.lines() {
                    o.push_str("        ");
                    o.push_str(line);
                    o.push('\n');
                }
            }
            o.push_str(&format!(
                "      type_description_hash: {}\n",
                scalar(&t.type_description_hash)
            ));
            o.push_str(&format!("    message_count: {}\n", t.message_count));
        }
        o.push_str("compression_format: \"\"\n");
        o.push_str("compression_mode: \"\"\n");
        o.push_str("relative_file_paths:");
        if self.relative_file_paths.is_empty() {
            o.push_str(" []\n");
        } else {
            o.push('\n');
        }
        for p in &self.relative_file_paths {
            o.push_str(&format!("  - {}\n", scalar(p)));
        }
        o.push_str("files:");
        if self.files.is_empty() {
            o.push_str(" []\n");
        } else {
            o.push('\n');
        }
        for f in &self.files {
            o.push_str(&format!("  - path: {}\n", scalar(&f.path)));
            o.push_str(&format!(
                "    starting_time:\n      nanoseconds_since_epoch: {}\n",
                f.starting_time_ns
            ));
            o.push_str(&format!(
                "    duration:\n      nanoseconds: {}\n",
                f.duration_ns
            ));
            o.push_str(&format!("    message_count: {}\n", f.message_count));
        }
        o.push_str("custom_data: ~\n");
        o.push_str(&format!("ros_distro: {ROS_DISTRO}"));
        o
    }
}

/// A YAML scalar as yaml-cpp would emit it: plain when safe, double-quoted otherwise.
fn scalar(s: &str) -> String {
    let plain = !s.is_empty()
        && !s.starts_with(|c: char| "-?:,[]{}#&*!|>'\"%@` ".contains(c))
        && !s.ends_with(' ')
        && !s.contains(": ")
        && !s.contains(" #")
        && s.chars().all(|c| !c.is_control());
    if plain {
        return s.to_owned();
    }
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if c.is_control() => out.push_str(&format!("\\x{:02x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_has_rosbag2_v9_shape() {
        let m = BagMetadata {
            starting_time_ns: 5,
            duration_ns: 10,
            message_count: 2,
            topics: vec![TopicEntry {
                name: "/a".into(),
                type_name: "std_msgs/msg/Bool".into(),
                serialization_format: "cdr".into(),
                offered_qos_profiles: crate::qos::to_channel_yaml(&[
                    crate::qos::QosProfile::reliable(),
                ]),
                type_description_hash: "RIHS01_00".into(),
                message_count: 2,
            }],
            relative_file_paths: vec!["run_0.mcap".into()],
            files: vec![],
        };
        let y = m.to_yaml();
        assert!(
            y.starts_with("version: 9\nstorage_identifier: mcap\nduration:\n  nanoseconds: 10\n")
        );
        assert!(y.contains("  - topic_metadata:\n      name: /a\n"));
        assert!(y.contains(
            "      offered_qos_profiles:\n        - history: unknown\n          depth: 0\n"
        ));
        assert!(y.contains("    message_count: 2\ncompression_format: \"\"\n"));
        assert!(y.ends_with("ros_distro: jazzy"));
        assert_eq!(scalar(""), "\"\"");
        assert_eq!(scalar("a: b"), "\"a: b\"");
    }
}
