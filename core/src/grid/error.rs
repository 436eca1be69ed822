//! Why a grid could not be built or exported.
use phantom_msgs::PointCloudError;

/// A grid input or output request that cannot be honoured. Never a panic: a node logs it and
/// keeps running.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// The cloud's layout cannot be read as x, y, z f32 (missing field, wrong datatype,
    /// truncated data, ...).
    #[error("unusable point cloud: {0}")]
    Cloud(#[from] PointCloudError),
    /// The IMU orientation cannot be used for levelling (non-finite, or far from unit norm as
    /// the BNO055 reports an all-zero quaternion before its fusion has converged).
    #[error("unusable IMU orientation (x {x}, y {y}, z {z}, w {w}): {reason}")]
    BadOrientation {
        /// Quaternion x.
        x: f64,
        /// Quaternion y.
        y: f64,
        /// Quaternion z.
        z: f64,
        /// Quaternion w.
        w: f64,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A height band index past the configured bands.
    #[error("no height band {band}: the grid has {bands}")]
    NoSuchBand {
        /// Index asked for.
        band: usize,
        /// Bands configured.
        bands: usize,
    },
    /// The observation buffer has the wrong length.
    #[error("observation buffer holds {found} f32, the grid needs {expected} (bands × cells_y × cells_x)")]
    ObservationLength {
        /// Needed length.
        expected: usize,
        /// Given length.
        found: usize,
    },
}
