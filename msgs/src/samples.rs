//! Sample messages of every supported type with awkward values: odd-length and UTF-8 strings,
//! empty and non-empty sequences, filled covariances, negative, extreme and NaN values.
//!
//! The interop tests send these through rclpy, the bag tests through the Python MCAP readers.
//! NaN is the only non-finite value used, so a JSON `null` can stand for it on the Python side.
use serde_json::Value;

use crate::livox_cloud::{livox_cloud, LivoxPoint};
use crate::message::RosMessage;
use crate::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use crate::CdrError;

/// One encoded sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// ROS type name.
    pub type_name: &'static str,
    /// Full CDR payload as Phantom encodes it.
    pub cdr: Vec<u8>,
    /// The value as JSON with `.msg` field names (NaN as `null`).
    pub json: Value,
}

fn sample<T: RosMessage>(msg: &T) -> Result<Sample, CdrError> {
    Ok(Sample {
        type_name: T::TYPE_NAME,
        cdr: msg.to_cdr()?,
        json: serde_json::to_value(msg).map_err(|e| CdrError::Encode {
            type_name: T::TYPE_NAME,
            detail: e.to_string(),
        })?,
    })
}

fn header(i: u32) -> Header {
    let frames = ["", "a", "odom", "base_link", "livox_frame", "ünïcødé"];
    Header {
        stamp: Time {
            sec: -3 + i as i32 * 1_000_003,
            nanosec: 999_999_999 - i,
        },
        frame_id: frames[i as usize % frames.len()].to_owned(),
    }
}

fn covariance36(seed: f64) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (i, v) in c.iter_mut().enumerate() {
        *v = if i % 7 == 0 {
            seed * (i as f64 + 1.0)
        } else {
            -1e-9 * i as f64
        };
    }
    c
}

fn covariance9(seed: f64) -> [f64; 9] {
    let mut c = [0.0; 9];
    for (i, v) in c.iter_mut().enumerate() {
        *v = seed - i as f64 * 0.125;
    }
    c
}

fn pose(i: f64) -> Pose {
    Pose {
        position: Point {
            x: 1.5 * i,
            y: -2.25,
            z: f64::MIN_POSITIVE,
        },
        orientation: Quaternion::from_yaw(0.3 * i - 1.0),
    }
}

fn twist(i: f64) -> Twist {
    Twist {
        linear: Vector3 {
            x: 0.6 * i,
            y: -0.0,
            z: 1e300,
        },
        angular: Vector3 {
            x: -1e-300,
            y: 0.0,
            z: -6.0 + i,
        },
    }
}

/// Every supported type, several values each.
pub fn all() -> Result<Vec<Sample>, CdrError> {
    let mut out = Vec::new();
    for i in 0..3u32 {
        std_samples(i, &mut out)?;
        geometry_samples(i, &mut out)?;
        sensor_and_nav_samples(i, &mut out)?;
        diagnostic_livox_and_lifecycle_samples(i, &mut out)?;
    }
    Ok(out)
}

/// Sample `i` of each builtin_interfaces, rosgraph_msgs and std_msgs type, in `out`.
fn std_samples(i: u32, out: &mut Vec<Sample>) -> Result<(), CdrError> {
    out.push(sample(&Time {
        sec: [0, -1, i32::MAX][i as usize],
        nanosec: [0, 1, 999_999_999][i as usize],
    })?);
    out.push(sample(&Clock {
        clock: Time {
            sec: 1_700_000_000 + i as i32,
            nanosec: 123 * i,
        },
    })?);
    out.push(sample(&Duration {
        sec: [i32::MIN, 0, 7][i as usize],
        nanosec: 5 * i,
    })?);
    out.push(sample(&header(i))?);
    out.push(sample(&Bool { data: i % 2 == 1 })?);
    out.push(sample(&StringMsg {
        data: ["", "odd", "even"][i as usize].to_owned(),
    })?);
    let dims: Vec<_> = (0..i)
        .map(|d| MultiArrayDimension {
            label: "xyz"[..d as usize + 1].to_owned(),
            size: 3 + d,
            stride: 9 / (d + 1),
        })
        .collect();
    out.push(sample(&MultiArrayDimension {
        label: "rows".into(),
        size: i,
        stride: u32::MAX - i,
    })?);
    out.push(sample(&MultiArrayLayout {
        dim: dims.clone(),
        data_offset: i,
    })?);
    out.push(sample(&Float32MultiArray {
        layout: MultiArrayLayout {
            dim: dims,
            data_offset: 1,
        },
        data: (0..i * 3)
            .map(|k| k as f32 * -0.1 + if k == 2 { f32::NAN } else { 0.0 })
            .collect(),
    })?);
    Ok(())
}

/// Sample `i` of each geometry_msgs type, in `out`.
fn geometry_samples(i: u32, out: &mut Vec<Sample>) -> Result<(), CdrError> {
    let f = f64::from(i);
    out.push(sample(&Vector3 {
        x: -f,
        y: f64::NAN,
        z: 1e-12,
    })?);
    out.push(sample(&Point {
        x: 0.1 * f,
        y: -7.0,
        z: f64::MAX,
    })?);
    out.push(sample(&Quaternion::from_yaw(f - 1.0))?);
    out.push(sample(&pose(f))?);
    out.push(sample(&PoseStamped {
        header: header(i + 1),
        pose: pose(-f),
    })?);
    out.push(sample(&PoseWithCovariance {
        pose: pose(f),
        covariance: covariance36(0.5 + f),
    })?);
    out.push(sample(&twist(f))?);
    out.push(sample(&TwistStamped {
        header: header(i + 2),
        twist: twist(-f),
    })?);
    out.push(sample(&TwistWithCovariance {
        twist: twist(f),
        covariance: covariance36(-f),
    })?);
    Ok(())
}

/// Sample `i` of each sensor_msgs and nav_msgs type, in `out`.
fn sensor_and_nav_samples(i: u32, out: &mut Vec<Sample>) -> Result<(), CdrError> {
    let f = f64::from(i);
    out.push(sample(&PointField {
        name: ["x", "intensity", "ring"][i as usize].into(),
        offset: 4 * i,
        datatype: 1 + i as u8 * 3,
        count: 1 + i,
    })?);
    let points: Vec<LivoxPoint> = (0..i * 5)
        .map(|k| LivoxPoint {
            x: k as f32,
            y: -(k as f32),
            z: if k == 3 { f32::NAN } else { 0.5 },
            intensity: 100.0,
            tag: k as u8,
            line: (k % 4) as u8,
            timestamp: 1.7e18 + f64::from(k),
        })
        .collect();
    let mut cloud = livox_cloud(header(i), &points);
    cloud.is_dense = i != 1;
    out.push(sample(&cloud)?);
    out.push(sample(&Imu {
        header: header(i),
        orientation: Quaternion::from_yaw(f),
        orientation_covariance: if i == 0 {
            [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        } else {
            covariance9(f)
        },
        angular_velocity: Vector3 {
            x: 0.01,
            y: -0.02,
            z: f,
        },
        angular_velocity_covariance: covariance9(0.001),
        linear_acceleration: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 9.80665,
        },
        linear_acceleration_covariance: covariance9(f64::NAN),
    })?);
    out.push(sample(&Odometry {
        header: header(i),
        child_frame_id: ["base_link", "", "b"][i as usize].into(),
        pose: PoseWithCovariance {
            pose: pose(f),
            covariance: covariance36(0.01),
        },
        twist: TwistWithCovariance {
            twist: twist(f),
            covariance: covariance36(0.02 * f),
        },
    })?);
    let info = MapMetaData {
        map_load_time: Time {
            sec: 12,
            nanosec: i,
        },
        resolution: 0.05 + 0.01 * i as f32,
        width: 2 + i,
        height: 3,
        origin: pose(-f),
    };
    out.push(sample(&info)?);
    out.push(sample(&OccupancyGrid {
        header: header(i),
        info,
        data: (0..(2 + i) * 3)
            .map(|k| [-1i8, 0, 100, 57][k as usize % 4])
            .collect(),
    })?);
    out.push(sample(&Path {
        header: header(i),
        poses: (0..i)
            .map(|k| PoseStamped {
                header: header(k),
                pose: pose(f64::from(k)),
            })
            .collect(),
    })?);
    Ok(())
}

/// Sample `i` of each diagnostic_msgs, livox_ros_driver2 and lifecycle_msgs type, in `out`.
fn diagnostic_livox_and_lifecycle_samples(i: u32, out: &mut Vec<Sample>) -> Result<(), CdrError> {
    let cp = |k: u32| CustomPoint {
        offset_time: k * 1000,
        x: k as f32 * 0.5,
        y: -1.0,
        z: if k == 1 { f32::NAN } else { 0.25 },
        reflectivity: (k * 40) as u8,
        tag: 0x10,
        line: (k % 4) as u8,
    };
    let kv = |k: u32| KeyValue {
        key: ["", "compute_ms", "ünïcødé key"][k as usize % 3].to_owned(),
        value: ["", "12.5", "odd"][(k as usize + 1) % 3].to_owned(),
    };
    out.push(sample(&kv(i))?);
    let status = |k: u32| DiagnosticStatus {
        level: [
            DiagnosticStatus::OK,
            DiagnosticStatus::WARN,
            DiagnosticStatus::ERROR,
            DiagnosticStatus::STALE,
        ][k as usize % 4],
        name: ["phantom: grid_policy", "", "imu"][k as usize % 3].to_owned(),
        message: ["", "input stale: /bno055/imu", "ok"][k as usize % 3].to_owned(),
        hardware_id: ["livox_mid360", "", "bno055 ü"][k as usize % 3].to_owned(),
        values: (0..k).map(kv).collect(),
    };
    out.push(sample(&status(i))?);
    out.push(sample(&DiagnosticArray {
        header: header(i),
        status: (0..[0, 2, 3][i as usize]).map(|k| status(k + i)).collect(),
    })?);
    out.push(sample(&cp(i))?);
    out.push(sample(&CustomMsg {
        header: header(i),
        timebase: 1_700_000_000_123_456_789 + u64::from(i),
        point_num: i * 2,
        lidar_id: i as u8,
        rsvd: [i as u8, 0, 255],
        points: (0..i * 2).map(cp).collect(),
    })?);
    out.push(sample(&lifecycle_state(i))?);
    out.push(sample(&lifecycle_transition(i))?);
    out.push(sample(&lifecycle_description(i))?);
    out.push(sample(&TransitionEvent {
        timestamp: [0, 1_700_000_000_123_456_789, u64::MAX][i as usize],
        transition: lifecycle_transition(i + 1),
        start_state: lifecycle_state(i),
        goal_state: lifecycle_state(i + 2),
    })?);
    Ok(())
}

fn lifecycle_state(i: u32) -> State {
    let (id, label) = [
        (State::PRIMARY_STATE_UNCONFIGURED, "unconfigured"),
        (State::TRANSITION_STATE_ERRORPROCESSING, "errorprocessing"),
        (State::PRIMARY_STATE_UNKNOWN, ""),
        (255, "ünïcødé"),
    ][i as usize % 4];
    State {
        id,
        label: label.to_owned(),
    }
}

fn lifecycle_transition(i: u32) -> Transition {
    let (id, label) = [
        (Transition::TRANSITION_CONFIGURE, "configure"),
        (Transition::TRANSITION_ON_ERROR_ERROR, "transition_error"),
        (Transition::TRANSITION_CREATE, ""),
        (Transition::TRANSITION_CALLBACK_SUCCESS, "odd"),
    ][i as usize % 4];
    Transition {
        id,
        label: label.to_owned(),
    }
}

fn lifecycle_description(i: u32) -> TransitionDescription {
    TransitionDescription {
        transition: lifecycle_transition(i + 2),
        start_state: lifecycle_state(i + 1),
        goal_state: lifecycle_state(i + 3),
    }
}

fn service_sample<T: ServiceHalf>(type_name: &'static str, msg: &T) -> Result<Sample, CdrError> {
    Ok(Sample {
        type_name,
        cdr: msg.to_cdr()?,
        json: serde_json::to_value(msg).map_err(|e| CdrError::Encode {
            type_name,
            detail: e.to_string(),
        })?,
    })
}

/// Both halves of every lifecycle service, several values each (`type_name` is
/// `lifecycle_msgs/srv/Name_Request` or `_Response`).
pub fn lifecycle_services() -> Result<Vec<Sample>, CdrError> {
    let mut out = Vec::new();
    for name in [
        "lifecycle_msgs/srv/GetState_Request",
        "lifecycle_msgs/srv/GetAvailableStates_Request",
        "lifecycle_msgs/srv/GetAvailableTransitions_Request",
    ] {
        out.push(service_sample(name, &Empty::default())?);
    }
    for i in 0..3u32 {
        out.push(service_sample(
            ChangeStateRequest::TYPE_NAME,
            &ChangeStateRequest {
                transition: lifecycle_transition(i),
            },
        )?);
        out.push(service_sample(
            ChangeStateResponse::TYPE_NAME,
            &ChangeStateResponse { success: i == 1 },
        )?);
        out.push(service_sample(
            GetStateResponse::TYPE_NAME,
            &GetStateResponse {
                current_state: lifecycle_state(i),
            },
        )?);
        out.push(service_sample(
            GetAvailableStatesResponse::TYPE_NAME,
            &GetAvailableStatesResponse {
                available_states: (0..i * 2).map(lifecycle_state).collect(),
            },
        )?);
        out.push(service_sample(
            GetAvailableTransitionsResponse::TYPE_NAME,
            &GetAvailableTransitionsResponse {
                available_transitions: (0..i * 2).map(lifecycle_description).collect(),
            },
        )?);
    }
    Ok(out)
}
