//! The ROS 2 command line: `--ros-args --params-file F -p name:=value -r from:=to ... [--]`.
//!
//! Parsed by hand (as rcl does) so every node accepts exactly what `ros2 run` and launch files
//! pass: several `--ros-args` blocks, `--remap`/`-r`, `--param`/`-p`, `--params-file`,
//! `--log-level`, `--enclave` (accepted, unused), and `__node:=`/`__ns:=` special remaps.
//! Arguments outside `--ros-args` blocks are returned for the node's own parser.
use std::path::PathBuf;

/// What the ROS arguments asked for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RosArgs {
    /// Parameter files in the order given (later files win).
    pub params_files: Vec<PathBuf>,
    /// `-p name:=value` overrides, in order (later wins; they win over files).
    pub params: Vec<(String, String)>,
    /// `-r from:=to` topic remaps.
    pub remaps: Vec<(String, String)>,
    /// `__node:=name`.
    pub node_name: Option<String>,
    /// `__ns:=/namespace`.
    pub namespace: Option<String>,
    /// `--log-level LEVEL` (or `name:=LEVEL`).
    pub log_level: Option<String>,
    /// Arguments that were not ROS arguments.
    pub rest: Vec<String>,
}

/// A malformed ROS argument.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RosArgsError {
    /// A flag at the end of the command line without its value.
    #[error("`{0}` needs a value after it")]
    MissingValue(String),
    /// `-p` or `-r` whose value is not `name:=value`.
    #[error("`{flag} {value}`: expected `name:=value`")]
    NotAssignment {
        /// The flag.
        flag: String,
        /// What followed it.
        value: String,
    },
    /// A flag rcl does not know inside `--ros-args`.
    #[error("unknown ROS argument `{0}` (inside --ros-args)")]
    Unknown(String),
}

fn assignment(flag: &str, value: &str) -> Result<(String, String), RosArgsError> {
    match value.split_once(":=") {
        Some((k, v)) if !k.is_empty() => Ok((k.to_owned(), v.to_owned())),
        _ => Err(RosArgsError::NotAssignment {
            flag: flag.to_owned(),
            value: value.to_owned(),
        }),
    }
}

impl RosArgs {
    /// Parses the arguments after the program name.
    pub fn parse<I: IntoIterator<Item = String>>(args: I) -> Result<Self, RosArgsError> {
        let mut out = Self::default();
        let mut it = args.into_iter();
        let mut in_ros = false;
        while let Some(arg) = it.next() {
            if arg == "--ros-args" {
                in_ros = true;
                continue;
            }
            if !in_ros {
                out.rest.push(arg);
                continue;
            }
            let mut value = |flag: &str| {
                it.next()
                    .ok_or_else(|| RosArgsError::MissingValue(flag.to_owned()))
            };
            match arg.as_str() {
                "--" => in_ros = false,
                "-p" | "--param" => {
                    let v = value(&arg)?;
                    out.params.push(assignment(&arg, &v)?);
                }
                "-r" | "--remap" => {
                    let v = value(&arg)?;
                    let (from, to) = assignment(&arg, &v)?;
                    match from.as_str() {
                        "__node" | "__name" => out.node_name = Some(to),
                        "__ns" => out.namespace = Some(to),
                        _ => out.remaps.push((from, to)),
                    }
                }
                "--params-file" => out.params_files.push(PathBuf::from(value(&arg)?)),
                "--log-level" => {
                    let v = value(&arg)?;
                    out.log_level =
                        Some(v.split_once(":=").map_or(v.clone(), |(_, l)| l.to_owned()));
                }
                "-e" | "--enclave" => {
                    value(&arg)?;
                }
                "--disable-rosout-logs"
                | "--enable-rosout-logs"
                | "--disable-stdout-logs"
                | "--enable-stdout-logs"
                | "--disable-external-lib-logs"
                | "--enable-external-lib-logs" => {}
                other => return Err(RosArgsError::Unknown(other.to_owned())),
            }
        }
        Ok(out)
    }

    /// The topic `name` after remapping (exact match on the name as the node wrote it, with or
    /// without the leading `/`, as rcl matches relative and absolute names).
    pub fn remap(&self, name: &str) -> String {
        let bare = name.trim_start_matches('/');
        for (from, to) in self.remaps.iter().rev() {
            if from == name || from.trim_start_matches('/') == bare {
                return to.clone();
            }
        }
        name.to_owned()
    }
}

/// `ROS_DOMAIN_ID` as rcl reads it: unset or empty is 0; anything else must be 0..=232.
pub fn domain_id_from_env(value: Option<&str>) -> Result<u16, String> {
    match value.map(str::trim) {
        None | Some("") => Ok(0),
        Some(v) => match v.parse::<u16>() {
            Ok(id) if id <= 232 => Ok(id),
            _ => Err(format!("ROS_DOMAIN_ID={v:?} is not a domain id (0..=232)")),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn parses_what_ros2_run_and_launch_pass() {
        let a = RosArgs::parse(args(
            "--model m --ros-args --params-file a.yaml -p rate_hz:=10 --param x.y:=[1,2] \
             -r /cmd_vel:=/robot/cmd_vel -r __node:=uc -r __ns:=/r1 --log-level debug -- tail \
             --ros-args --params-file b.yaml",
        ))
        .expect("valid");
        assert_eq!(
            a.params_files,
            [PathBuf::from("a.yaml"), PathBuf::from("b.yaml")]
        );
        assert_eq!(
            a.params,
            [
                ("rate_hz".into(), "10".into()),
                ("x.y".into(), "[1,2]".into())
            ]
        );
        assert_eq!(
            a.remaps,
            [("/cmd_vel".to_owned(), "/robot/cmd_vel".to_owned())]
        );
        assert_eq!(a.node_name.as_deref(), Some("uc"));
        assert_eq!(a.namespace.as_deref(), Some("/r1"));
        assert_eq!(a.log_level.as_deref(), Some("debug"));
        assert_eq!(a.rest, args("--model m tail"));
        assert_eq!(a.remap("cmd_vel"), "/robot/cmd_vel");
        assert_eq!(a.remap("/livox/lidar"), "/livox/lidar");
    }

    #[test]
    fn bad_arguments_are_named() {
        assert_eq!(
            RosArgs::parse(args("--ros-args -p")),
            Err(RosArgsError::MissingValue("-p".into()))
        );
        assert!(matches!(
            RosArgs::parse(args("--ros-args -p novalue")),
            Err(RosArgsError::NotAssignment { .. })
        ));
        assert_eq!(
            RosArgs::parse(args("--ros-args --bogus")),
            Err(RosArgsError::Unknown("--bogus".into()))
        );
    }

    #[test]
    fn domain_id_follows_rcl() {
        assert_eq!(domain_id_from_env(None), Ok(0));
        assert_eq!(domain_id_from_env(Some("")), Ok(0));
        assert_eq!(domain_id_from_env(Some("42")), Ok(42));
        assert!(domain_id_from_env(Some("233")).is_err());
        assert!(domain_id_from_env(Some("x")).is_err());
    }
}
