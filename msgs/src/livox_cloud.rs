//! The Livox driver's PointCloud2 layout (`xfer_format: 0`, `LivoxPointXyzrtlt`).
//!
//! x, y, z, intensity as f32 at 0/4/8/12, tag u8 at 16, line u8 at 17, timestamp f64 at 18
//! (unaligned), point_step 26, height 1. Used to build test clouds and by the simulator so that
//! simulated scans take exactly the path real ones take.
use crate::types::sensor_msgs::{PointCloud2, PointField};
use crate::types::std_msgs::Header;

/// Bytes per Livox point.
pub const LIVOX_POINT_STEP: u32 = 26;

/// One Livox point.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LivoxPoint {
    /// x, m, in the lidar frame.
    pub x: f32,
    /// y, m.
    pub y: f32,
    /// z, m.
    pub z: f32,
    /// Reflectivity as f32.
    pub intensity: f32,
    /// Livox tag.
    pub tag: u8,
    /// Laser line (0..3 on a Mid-360).
    pub line: u8,
    /// Absolute time of the point, ns as f64 (as the driver writes it).
    pub timestamp: f64,
}

/// The seven fields of the Livox layout.
pub fn livox_fields() -> Vec<PointField> {
    let f = |name: &str, offset, datatype| PointField {
        name: name.into(),
        offset,
        datatype,
        count: 1,
    };
    vec![
        f("x", 0, PointField::FLOAT32),
        f("y", 4, PointField::FLOAT32),
        f("z", 8, PointField::FLOAT32),
        f("intensity", 12, PointField::FLOAT32),
        f("tag", 16, PointField::UINT8),
        f("line", 17, PointField::UINT8),
        f("timestamp", 18, PointField::FLOAT64),
    ]
}

/// Builds a Livox-layout cloud from points.
pub fn livox_cloud(header: Header, points: &[LivoxPoint]) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * LIVOX_POINT_STEP as usize);
    for p in points {
        data.extend_from_slice(&p.x.to_le_bytes());
        data.extend_from_slice(&p.y.to_le_bytes());
        data.extend_from_slice(&p.z.to_le_bytes());
        data.extend_from_slice(&p.intensity.to_le_bytes());
        data.push(p.tag);
        data.push(p.line);
        data.extend_from_slice(&p.timestamp.to_le_bytes());
    }
    let width = u32::try_from(points.len()).unwrap_or(u32::MAX);
    PointCloud2 {
        header,
        height: 1,
        width,
        fields: livox_fields(),
        is_bigendian: false,
        point_step: LIVOX_POINT_STEP,
        row_step: width.saturating_mul(LIVOX_POINT_STEP),
        data,
        is_dense: true,
    }
}
