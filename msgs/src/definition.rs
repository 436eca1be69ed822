//! rosbag2-style concatenated message definitions (the MCAP `ros2msg` schema text).
//!
//! Reproduces `rosbag2_cpp::LocalMessageDefinitionSource::get_full_text` for `.msg` files:
//! the root text first; then, depth first, each dependency not seen before, preceded by `\n`,
//! a line of 80 `=` and `MSG: pkg/Type`. Dependencies of a text are the non-primitive field
//! types at the start of its lines, qualified with the text's own package when unqualified,
//! and visited in sorted order (rosbag2 keeps them in a `std::set`).
use std::collections::{BTreeSet, HashSet};

use crate::interfaces::{self, InterfaceFile};

/// The line rosbag2 puts before each dependency.
pub const SEPARATOR: &str =
    "================================================================================\n";

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// A definition could not be assembled.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DefinitionError {
    /// The type (or one it depends on) is not among the vendored interfaces.
    #[error("no vendored .msg definition for `{0}` (needed for the concatenated definition)")]
    Unknown(String),
}

/// The full rosbag2 definition of `type_name` (`pkg/msg/Name` or `pkg/Name`).
pub fn concatenated(type_name: &str) -> Result<String, DefinitionError> {
    let root =
        interfaces::lookup(type_name).ok_or_else(|| DefinitionError::Unknown(type_name.into()))?;
    let mut seen = HashSet::new();
    let mut out = String::new();
    append(root, &mut seen, &mut out)?;
    Ok(out)
}

fn append(
    file: &InterfaceFile,
    seen: &mut HashSet<String>,
    out: &mut String,
) -> Result<(), DefinitionError> {
    out.push_str(file.text);
    for dep in dependencies(file.text, file.package) {
        if seen.insert(dep.clone()) {
            let dep_file =
                interfaces::lookup(&dep).ok_or_else(|| DefinitionError::Unknown(dep.clone()))?;
            out.push('\n');
            out.push_str(SEPARATOR);
            out.push_str("MSG: ");
            out.push_str(&dep);
            out.push('\n');
            append(dep_file, seen, out)?;
        }
    }
    Ok(())
}

/// Non-primitive field types named at the start of the text's lines, as `pkg/Type`, sorted.
pub fn dependencies(text: &str, package: &str) -> BTreeSet<String> {
    let mut deps = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim_start();
        let end = line
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '/'))
            .unwrap_or(line.len());
        let (ty, rest) = line.split_at(end);
        // rosbag2's regex: the type, an optional `[...]`, then at least one whitespace.
        let rest = match rest.strip_prefix('[') {
            Some(r) => match r.find(']') {
                Some(i) => &r[i + 1..],
                None => continue,
            },
            None => rest,
        };
        if ty.is_empty() || !rest.starts_with(char::is_whitespace) || PRIMITIVES.contains(&ty) {
            continue;
        }
        deps.insert(if ty.contains('/') {
            ty.to_owned()
        } else {
            format!("{package}/{ty}")
        });
    }
    deps
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_stamped_matches_rosbag2_layout() {
        let text = concatenated("geometry_msgs/msg/PoseStamped").expect("vendored");
        let blocks: Vec<&str> = text
            .split(SEPARATOR)
            .skip(1)
            .map(|b| b.lines().next().unwrap_or_default())
            .collect();
        // Sorted at each level, depth first: Pose → Point, Quaternion; then Header → Time.
        assert_eq!(
            blocks,
            [
                "MSG: geometry_msgs/Pose",
                "MSG: geometry_msgs/Point",
                "MSG: geometry_msgs/Quaternion",
                "MSG: std_msgs/Header",
                "MSG: builtin_interfaces/Time"
            ]
        );
        assert!(text.starts_with("# A Pose with reference coordinate frame and timestamp\n"));
    }

    #[test]
    fn comments_and_constants_are_not_dependencies() {
        let deps = dependencies(
            "# Header h\nuint8 A=1\nstring s\nFoo[] f\nbar_msgs/Baz[3] b\n",
            "p",
        );
        assert_eq!(
            deps.into_iter().collect::<Vec<_>>(),
            ["bar_msgs/Baz", "p/Foo"]
        );
    }

    #[test]
    fn unknown_type_is_an_error() {
        assert_eq!(
            concatenated("foo_msgs/msg/Bar"),
            Err(DefinitionError::Unknown("foo_msgs/msg/Bar".into()))
        );
    }
}
