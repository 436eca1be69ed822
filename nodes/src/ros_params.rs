//! A node's settings as ROS 2 parameters, served through ros2-client's `rcl_interfaces`
//! services (ListParameters, GetParameters, DescribeParameters, SetParameters), so
//! `ros2 param list / get / set` and rclpy's parameter client see what the node runs with.
//!
//! Every leaf of the settings struct, after layering and after the model's self-description,
//! is declared under its dotted name (`grid.resolution_m`, `safety.max_v_m_s`) with the value
//! the node runs with. Nested lists (height bands) are declared flattened, as a double array
//! of their pairs. Map keys that are not parameter-name tokens (the recorder's topic names)
//! are left out. A SetParameters request for a name the node may change while driving (see
//! [`ServedParams::runtime`]) is checked by building and validating the whole settings struct
//! with the new value; the node picks up accepted changes through [`LiveParams::changed`].
//! Any other name is refused with the reason: it is read at start-up.
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use ros2_client::{NodeOptions, ParameterValue};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;

/// Which parameters may change while the node runs, and how a changed settings struct is
/// checked.
pub struct ServedParams<T> {
    /// Dotted names (or prefixes ending in `.`) accepted while running.
    pub runtime: &'static [&'static str],
    /// Validates a whole candidate struct; the error says what is wrong.
    pub validate: fn(&T) -> Result<(), String>,
}

impl<T> std::fmt::Debug for ServedParams<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedParams")
            .field("runtime", &self.runtime)
            .finish_non_exhaustive()
    }
}

/// The safety limits and input timeouts: what every command-publishing node lets an operator
/// tighten or relax while driving (the required inputs are a start-up choice).
pub const SAFETY_RUNTIME: &[&str] = &[
    "safety.max_v_m_s",
    "safety.max_omega_rad_s",
    "safety.max_accel_m_s2",
    "safety.max_angular_accel_rad_s2",
    "safety.max_rate_dt_s",
    "safety.cloud_timeout_s",
    "safety.imu_timeout_s",
    "safety.odom_timeout_s",
];

/// The settings the node runs with, updated by accepted SetParameters requests.
#[derive(Debug)]
pub struct LiveParams<T> {
    current: Arc<Mutex<T>>,
    generation: Arc<AtomicU64>,
    seen: u64,
}

impl<T: Clone> LiveParams<T> {
    /// The settings, when a SetParameters request changed them since the last call.
    pub fn changed(&mut self) -> Option<T> {
        let g = self.generation.load(Ordering::Acquire);
        if g == self.seen {
            return None;
        }
        self.seen = g;
        self.current.lock().ok().map(|s| s.clone())
    }
}

fn is_token(key: &str) -> bool {
    !key.is_empty() && key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The settings' leaves as (dotted name, value), in name order.
pub fn flatten<T: Serialize>(settings: &T) -> Vec<(String, ParameterValue)> {
    let mut out = Vec::new();
    if let Ok(v) = serde_json::to_value(settings) {
        walk("", &v, &mut out);
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn walk(prefix: &str, v: &Value, out: &mut Vec<(String, ParameterValue)>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                if !is_token(k) {
                    continue;
                }
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&name, child, out);
            }
        }
        leaf => {
            if let Some(p) = to_parameter(leaf) {
                out.push((prefix.to_owned(), p));
            }
        }
    }
}

fn to_parameter(v: &Value) -> Option<ParameterValue> {
    Some(match v {
        Value::Bool(b) => ParameterValue::Boolean(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) if !n.is_f64() => ParameterValue::Integer(i),
            _ => ParameterValue::Double(n.as_f64()?),
        },
        Value::String(s) => ParameterValue::String(s.clone()),
        Value::Array(items) => {
            let flat: Vec<&Value> = items
                .iter()
                .flat_map(|i| match i {
                    Value::Array(inner) => inner.iter().collect::<Vec<_>>(),
                    other => vec![other],
                })
                .collect();
            if flat.iter().all(|i| i.is_string()) {
                ParameterValue::StringArray(
                    flat.iter()
                        .filter_map(|i| i.as_str().map(str::to_owned))
                        .collect(),
                )
            } else if flat.iter().all(|i| i.is_boolean()) {
                ParameterValue::BooleanArray(flat.iter().filter_map(|i| i.as_bool()).collect())
            } else if flat.iter().all(|i| i.is_i64() || i.is_u64()) {
                ParameterValue::IntegerArray(flat.iter().filter_map(|i| i.as_i64()).collect())
            } else {
                ParameterValue::DoubleArray(flat.iter().filter_map(|i| i.as_f64()).collect())
            }
        }
        Value::Null | Value::Object(_) => return None,
    })
}

fn to_json(p: &ParameterValue) -> Value {
    match p {
        ParameterValue::NotSet => Value::Null,
        ParameterValue::Boolean(b) => Value::Bool(*b),
        ParameterValue::Integer(i) => Value::from(*i),
        ParameterValue::Double(d) => Value::from(*d),
        ParameterValue::String(s) => Value::from(s.clone()),
        ParameterValue::ByteArray(b) => Value::from(b.clone()),
        ParameterValue::BooleanArray(b) => Value::from(b.clone()),
        ParameterValue::IntegerArray(i) => Value::from(i.clone()),
        ParameterValue::DoubleArray(d) => Value::from(d.clone()),
        ParameterValue::StringArray(s) => Value::from(s.clone()),
    }
}

fn set_dotted(tree: &mut Value, name: &str, value: Value) -> bool {
    let mut node = tree;
    let mut parts = name.split('.').peekable();
    while let Some(part) = parts.next() {
        let Value::Object(map) = node else {
            return false;
        };
        if parts.peek().is_none() {
            map.insert(part.to_owned(), value);
            return true;
        }
        match map.get_mut(part) {
            Some(child) => node = child,
            None => return false,
        }
    }
    false
}

/// `settings` with `name` set to `value`, validated; the error is the reason to give.
fn candidate<T: Serialize + DeserializeOwned>(
    settings: &T,
    served: &ServedParams<T>,
    name: &str,
    value: &ParameterValue,
) -> Result<T, String> {
    // Declaring a parameter sets it to the value the node already runs with: not a change.
    if flatten(settings)
        .iter()
        .any(|(n, v)| n == name && v == value)
    {
        return serde_json::to_value(settings)
            .and_then(serde_json::from_value)
            .map_err(|e| e.to_string());
    }
    let runtime = served
        .runtime
        .iter()
        .any(|r| *r == name || (r.ends_with('.') && name.starts_with(r)));
    if !runtime {
        return Err(format!(
            "`{name}` is read at start-up and cannot change while the node runs; restart it \
             with `--ros-args -p {name}:=...`"
        ));
    }
    let mut tree = serde_json::to_value(settings).map_err(|e| e.to_string())?;
    if !set_dotted(&mut tree, name, to_json(value)) {
        return Err(format!("`{name}` is not a parameter of this node"));
    }
    let new: T = serde_json::from_value(tree).map_err(|e| format!("`{name}`: {e}"))?;
    (served.validate)(&new).map_err(|e| format!("`{name}`: {e}"))?;
    Ok(new)
}

/// Node options that declare `settings`' parameters and accept changes as `served` says,
/// and the handle through which the node sees accepted changes.
pub fn node_options<T>(settings: &T, served: ServedParams<T>) -> (NodeOptions, LiveParams<T>)
where
    T: Serialize + DeserializeOwned + Clone + Send + 'static,
{
    let current = Arc::new(Mutex::new(settings.clone()));
    let generation = Arc::new(AtomicU64::new(0));
    let mut options = NodeOptions::new().enable_rosout(true);
    for (name, value) in flatten(settings) {
        if name != "use_sim_time" {
            options = options.declare_parameter(&name, value);
        }
    }
    let served = Arc::new(served);
    let (check_current, check_served) = (Arc::clone(&current), Arc::clone(&served));
    let validator = move |name: &str, value: &ParameterValue| -> Result<(), String> {
        let settings = check_current
            .lock()
            .map_err(|_| "settings lock poisoned".to_owned())?;
        candidate(&*settings, &check_served, name, value).map(|_| ())
    };
    let (apply_current, apply_generation) = (Arc::clone(&current), Arc::clone(&generation));
    let set_action = move |name: &str, value: &ParameterValue| -> Result<(), String> {
        let mut settings = apply_current
            .lock()
            .map_err(|_| "settings lock poisoned".to_owned())?;
        let new = candidate(&*settings, &served, name, value)?;
        if serde_json::to_value(&new).ok() != serde_json::to_value(&*settings).ok() {
            *settings = new;
            apply_generation.fetch_add(1, Ordering::AcqRel);
        }
        Ok(())
    };
    options = options
        .parameter_validator(Box::new(validator))
        .parameter_set_action(Box::new(set_action));
    (
        options,
        LiveParams {
            current,
            generation,
            seen: 0,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_core::safety::SafetySettings;

    #[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
    struct S {
        rate_hz: f64,
        cells: u32,
        bands: Vec<[f64; 2]>,
        topics: std::collections::BTreeMap<String, String>,
        safety: SafetySettings,
    }

    fn s() -> S {
        S {
            rate_hz: 10.0,
            cells: 24,
            bands: vec![[0.1, 0.4], [0.4, 0.8]],
            topics: [("/cmd_vel".to_owned(), "geometry_msgs/msg/Twist".to_owned())].into(),
            safety: SafetySettings::default(),
        }
    }

    fn served() -> ServedParams<S> {
        ServedParams {
            runtime: SAFETY_RUNTIME,
            validate: |s| s.safety.validate().map_err(|e| e.to_string()),
        }
    }

    #[test]
    fn every_leaf_is_a_parameter_with_its_ros_type() {
        let flat = flatten(&s());
        let get = |n: &str| flat.iter().find(|(k, _)| k == n).map(|(_, v)| v.clone());
        assert!(matches!(get("rate_hz"), Some(ParameterValue::Double(x)) if x == 10.0));
        assert!(matches!(get("cells"), Some(ParameterValue::Integer(24))));
        assert!(matches!(get("safety.max_v_m_s"), Some(ParameterValue::Double(x)) if x == 1.2));
        assert!(
            matches!(get("bands"), Some(ParameterValue::DoubleArray(v)) if v == [0.1, 0.4, 0.4, 0.8])
        );
        assert!(
            matches!(get("safety.required_inputs"), Some(ParameterValue::StringArray(v)) if v == ["cloud", "imu"])
        );
        assert!(flat.iter().all(|(k, _)| !k.contains('/')), "{flat:?}");
    }

    #[test]
    fn a_runtime_change_is_validated_and_a_start_up_one_refused_with_the_reason() {
        let ok = candidate(
            &s(),
            &served(),
            "safety.max_v_m_s",
            &ParameterValue::Double(0.5),
        )
        .expect("accepted");
        assert_eq!(ok.safety.max_v_m_s, 0.5);
        let bad = candidate(
            &s(),
            &served(),
            "safety.max_v_m_s",
            &ParameterValue::Double(-1.0),
        )
        .expect_err("negative");
        assert!(bad.contains("max_v_m_s"), "{bad}");
        let startup = candidate(&s(), &served(), "cells", &ParameterValue::Integer(32))
            .expect_err("start-up only");
        assert!(startup.contains("read at start-up"), "{startup}");
    }
}
