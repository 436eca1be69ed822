//! ROS 2 parameter files (`node: ros__parameters: {...}`) into typed settings structs.
//!
//! Layering, lowest first: the struct's defaults; the package's own file,
//! `share/phantom/params/<node>.yaml` found through the install prefix (the executable's node
//! name, so a node renamed with `-r __node:=x` still finds its defaults); each
//! `--params-file` in order (sections for `/**`, then the node's name with or without
//! namespace); then each `-p name:=value`. A layer sets only the names it holds. Nested
//! maps are parameters with dotted names (`grid.resolution_m`), as ROS 2 flattens them; `-p`
//! values are YAML scalars or lists, as rcl parses them. The merged tree is deserialized into
//! the settings struct, whose `#[serde(deny_unknown_fields)]` turns a typo into an error that
//! names the parameter.
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde_norway::{Mapping, Value};

use crate::ros_args::RosArgs;

/// Why the parameters could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// A file could not be read.
    #[error("cannot read params file {path}: {error}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A file is not YAML or not in the ROS 2 layout.
    #[error("params file {path}: {detail}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A `-p` value is not a YAML value.
    #[error("-p {name}:={value}: {detail}")]
    Override {
        /// Parameter name.
        name: String,
        /// Its text.
        value: String,
        /// What is wrong.
        detail: String,
    },
    /// The merged parameters do not fit the node's settings.
    #[error("parameters of node `{node}`: {detail}")]
    Settings {
        /// Node name.
        node: String,
        /// The deserializer's message (names the field).
        detail: String,
    },
}

/// Settings loaded from their layers, and which parameter names the layers set.
#[derive(Debug, Clone)]
pub struct Layered<T> {
    /// The settings.
    pub settings: T,
    /// The node's name (the executable's unless remapped).
    pub node: String,
    /// The package file that was layered under the user's, if one was found.
    pub package_file: Option<PathBuf>,
    tree: Value,
}

impl<T> Layered<T> {
    /// The same layers holding other `settings` (a node whose parameters hold several
    /// pipelines' settings checks each against its layers).
    pub fn with_settings<U>(&self, settings: U) -> Layered<U> {
        Layered {
            settings,
            node: self.node.clone(),
            package_file: self.package_file.clone(),
            tree: self.tree.clone(),
        }
    }

    /// Whether some layer (the package file, a params file, a `-p`) sets `dotted_name`
    /// (`grid.resolution_m`); `false` means the compiled default stands.
    pub fn is_set(&self, dotted_name: &str) -> bool {
        let mut node = &self.tree;
        for part in dotted_name.split('.') {
            match node.get(part) {
                Some(v) => node = v,
                None => return false,
            }
        }
        true
    }
}

/// What every node takes besides its own settings, from the same layers.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeLevel {
    /// Configure and activate at start (the lifecycle), so `ros2 run` drives without a
    /// lifecycle manager; `false` leaves the node unconfigured until one configures it.
    pub autostart: bool,
}

impl Default for NodeLevel {
    fn default() -> Self {
        Self { autostart: true }
    }
}

/// The names [`NodeLevel`] takes out of a node's parameters.
const NODE_LEVEL: &[&str] = &["autostart"];

/// The node-level parameters of the node whose executable is `default_name` (module docs).
pub fn node_level(default_name: &str, args: &RosArgs) -> Result<NodeLevel, ParamsError> {
    let (mut tree, node, _) = layers(default_name, args)?;
    let mut level = Mapping::new();
    if let Value::Mapping(map) = &mut tree {
        for name in NODE_LEVEL {
            if let Some(v) = map.remove(*name) {
                level.insert(Value::String((*name).to_owned()), v);
            }
        }
    }
    serde_norway::from_value(Value::Mapping(level)).map_err(|e| ParamsError::Settings {
        node,
        detail: e.to_string(),
    })
}

/// Loads the settings of the node whose executable is named `default_name` (its name unless
/// `-r __node:=` renames it) from its layers (module docs).
pub fn load<T: DeserializeOwned>(default_name: &str, args: &RosArgs) -> Result<T, ParamsError> {
    Ok(load_layered(default_name, args)?.settings)
}

/// As [`load`], keeping which names were set.
pub fn load_layered<T: DeserializeOwned>(
    default_name: &str,
    args: &RosArgs,
) -> Result<Layered<T>, ParamsError> {
    let (mut tree, node, package_file) = layers(default_name, args)?;
    if let Value::Mapping(map) = &mut tree {
        for name in NODE_LEVEL {
            map.remove(*name);
        }
    }
    let settings = serde_norway::from_value(tree.clone()).map_err(|e| ParamsError::Settings {
        node: node.clone(),
        detail: e.to_string(),
    })?;
    Ok(Layered {
        settings,
        node,
        package_file,
        tree,
    })
}

/// The merged parameter tree of a node's layers, its name and the package file found.
fn layers(
    default_name: &str,
    args: &RosArgs,
) -> Result<(Value, String, Option<PathBuf>), ParamsError> {
    let node = args.node_name.as_deref().unwrap_or(default_name);
    let mut tree = Value::Mapping(Mapping::new());
    let package_file =
        crate::install_layout::package_file("params", &format!("{default_name}.yaml"));
    if let Some(path) = &package_file {
        for section in node_sections(path, default_name, None)? {
            merge(&mut tree, section);
        }
    }
    for path in &args.params_files {
        for section in node_sections(path, node, args.namespace.as_deref())? {
            merge(&mut tree, section);
        }
    }
    for (name, value) in &args.params {
        let parsed: Value = serde_norway::from_str(value).map_err(|e| ParamsError::Override {
            name: name.clone(),
            value: value.clone(),
            detail: e.to_string(),
        })?;
        set_dotted(&mut tree, name, parsed);
    }
    Ok((tree, node.to_owned(), package_file))
}

/// The `ros__parameters` maps of `path` that apply to `node`, in the order they apply.
fn node_sections(
    path: &Path,
    node: &str,
    namespace: Option<&str>,
) -> Result<Vec<Value>, ParamsError> {
    let text = std::fs::read_to_string(path).map_err(|error| ParamsError::Read {
        path: path.to_owned(),
        error,
    })?;
    let syntax = |detail: String| ParamsError::Syntax {
        path: path.to_owned(),
        detail,
    };
    let doc: Value = serde_norway::from_str(&text).map_err(|e| syntax(e.to_string()))?;
    let Value::Mapping(top) = doc else {
        return Err(syntax("top level is not a map of node names".into()));
    };
    let full = match namespace {
        Some(ns) => format!("{}/{node}", ns.trim_end_matches('/')),
        None => format!("/{node}"),
    };
    let mut out = Vec::new();
    for key in ["/**", node, full.as_str()] {
        if let Some(section) = top.get(key) {
            let params = section
                .get("ros__parameters")
                .ok_or_else(|| syntax(format!("section `{key}` has no `ros__parameters`")))?;
            if !params.is_mapping() {
                return Err(syntax(format!("`{key}.ros__parameters` is not a map")));
            }
            out.push(params.clone());
        }
    }
    Ok(out)
}

fn merge(into: &mut Value, from: Value) {
    match (into, from) {
        (Value::Mapping(a), Value::Mapping(b)) => {
            for (k, v) in b {
                match a.get_mut(&k) {
                    Some(existing) if existing.is_mapping() && v.is_mapping() => merge(existing, v),
                    _ => {
                        a.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

fn set_dotted(tree: &mut Value, name: &str, value: Value) {
    let mut node = tree;
    let mut parts = name.split('.').peekable();
    while let Some(part) = parts.next() {
        if !node.is_mapping() {
            *node = Value::Mapping(Mapping::new());
        }
        let Value::Mapping(map) = node else { return };
        let key = Value::String(part.to_owned());
        if parts.peek().is_none() {
            map.insert(key, value);
            return;
        }
        node = map
            .entry(key)
            .or_insert_with(|| Value::Mapping(Mapping::new()));
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Grid {
        resolution_m: f64,
        cells: u32,
    }
    impl Default for Grid {
        fn default() -> Self {
            Self {
                resolution_m: 0.05,
                cells: 64,
            }
        }
    }
    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Settings {
        rate_hz: f64,
        stamped_cmd_vel: bool,
        grid: Grid,
    }
    impl Default for Settings {
        fn default() -> Self {
            Self {
                rate_hz: 10.0,
                stamped_cmd_vel: false,
                grid: Grid::default(),
            }
        }
    }

    fn file(text: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!(
            "phantom-params-{}-{}.yaml",
            std::process::id(),
            text.len()
        ));
        std::fs::write(&path, text).expect("write");
        path
    }

    #[test]
    fn defaults_files_and_overrides_layer_in_order() {
        let f = file("/**:\n  ros__parameters:\n    rate_hz: 5.0\nuc:\n  ros__parameters:\n    grid:\n      cells: 32\nother:\n  ros__parameters:\n    rate_hz: 1.0\n");
        let args = RosArgs {
            params_files: vec![f],
            params: vec![
                ("grid.resolution_m".into(), "0.1".into()),
                ("stamped_cmd_vel".into(), "true".into()),
            ],
            ..RosArgs::default()
        };
        let s: Settings = load("uc", &args).expect("loads");
        assert_eq!(
            s,
            Settings {
                rate_hz: 5.0,
                stamped_cmd_vel: true,
                grid: Grid {
                    resolution_m: 0.1,
                    cells: 32
                }
            }
        );
        assert_eq!(
            load::<Settings>("nobody", &RosArgs::default()).expect("defaults"),
            Settings::default()
        );
    }

    #[test]
    fn a_typo_or_wrong_type_names_the_parameter() {
        let args = RosArgs {
            params: vec![("grid.cellz".into(), "3".into())],
            ..RosArgs::default()
        };
        let e = load::<Settings>("uc", &args)
            .expect_err("unknown field")
            .to_string();
        assert!(e.contains("cellz"), "{e}");
        let args = RosArgs {
            params: vec![("rate_hz".into(), "fast".into())],
            ..RosArgs::default()
        };
        let e = load::<Settings>("uc", &args)
            .expect_err("wrong type")
            .to_string();
        assert!(e.contains("rate_hz") || e.contains("invalid type"), "{e}");
        let missing = RosArgs {
            params_files: vec!["/nonexistent.yaml".into()],
            ..RosArgs::default()
        };
        assert!(matches!(
            load::<Settings>("uc", &missing),
            Err(ParamsError::Read { .. })
        ));
        let bad = RosArgs {
            params_files: vec![file("uc:\n  rate_hz: 3\n")],
            ..RosArgs::default()
        };
        assert!(load::<Settings>("uc", &bad)
            .expect_err("layout")
            .to_string()
            .contains("ros__parameters"));
    }

    #[test]
    fn autostart_is_every_nodes_and_not_its_settings() {
        assert!(
            node_level("uc", &RosArgs::default())
                .expect("default")
                .autostart
        );
        let off = RosArgs {
            params: vec![("autostart".into(), "false".into())],
            ..RosArgs::default()
        };
        // The settings struct, which has no such field, does not see it.
        assert_eq!(
            load::<Settings>("uc", &off).expect("loads"),
            Settings::default()
        );
        assert!(!node_level("uc", &off).expect("off").autostart);
        let bad = RosArgs {
            params: vec![("autostart".into(), "maybe".into())],
            ..RosArgs::default()
        };
        let e = node_level("uc", &bad).expect_err("not a bool").to_string();
        assert!(e.contains("uc"), "{e}");
    }
}
