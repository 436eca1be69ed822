//! Row perception on the robot's own grid: labelled LiDAR scans in, their projection into the
//! node's occupancy grid, the steering measure of a model or heuristic against the labels, and
//! the heuristic baselines.
//!
//! **The labelled-scan format** ([`scan`]): JSON Lines, one [`LabelledScan`] per line, in the
//! robot frame (base_link: x forward, y left, m):
//!
//! ```json
//! {"id":"train1/image1","split":"train","points_xy_m":[[0.41,0.30],...],"points_xyz_m":[],
//!  "left_row":{"a_m":[0.32,0.32],"b_m":[1.07,0.37]},"right_row":{"a_m":[...],"b_m":[...]}}
//! ```
//!
//! - `points_xy_m`: a planar scan's returns (a 2D LiDAR in the plane of the crop), which the
//!   projection replicates at the middle of every height band of the grid; `points_xyz_m`: a
//!   3D scan's returns, z up from base_link. Either may be empty.
//! - `left_row`, `right_row`: the corridor's two crop rows, each a line through two points
//!   `a_m`, `b_m` (any two distinct points of the row); the left one has the larger y at the
//!   robot. From them [`RowGeometry`]: the robot's heading relative to the rows, its offset
//!   from the corridor's centre line and the rows' spacing.
//! - `split`: `train` or `validation` ([`scan::split_of`]: whole blocks of consecutive scans,
//!   so neighbouring, near-identical scans never straddle the split).
//!
//! Any labelled 2D or 3D scans can be written in it; [`plots`] converts the point plots of
//! `Felipe-Tommaselli/nn_lidar_perception` (real TerraSentia scans, hand-labelled; MIT), the
//! source of the real scans here (provenance: `train/tests/data/perception/README.md`).
//!
//! **The measure** ([`measure`], `phantom-train perception-eval`): each scan projected into
//! the grid exactly as the `under_canopy` node projects a cloud ([`project`]: a Livox cloud
//! through the node's `GridBuilder`), the model run through the node's command path, its ω's
//! sign against the labelled correction −heading − atan(offset / 1 m); the same for the
//! heuristics of [`heuristics`].
pub mod cnn;
pub mod decoder_import;
pub mod heuristics;
pub mod measure;
pub mod plots;
pub mod project;
pub mod scan;
pub mod scans_cmd;
pub mod stage2_encoder;
pub mod symmetric_export;
pub mod synthetic;
pub mod train_cmd;

pub use scan::{LabelledScan, RowGeometry, RowLine, Split};

/// Why labelled scans could not be read, converted or projected.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        source: std::io::Error,
    },
    /// A PNG could not be decoded.
    #[error("{path}: not a readable PNG: {source}")]
    Png {
        /// The file.
        path: String,
        /// The decoder's error.
        source: png::DecodingError,
    },
    /// A plot is not the size the plot geometry says.
    #[error("{path}: the plot is {found_w}×{found_h} px, the plot geometry says {want}×{want} px")]
    PlotSize {
        /// The file.
        path: String,
        /// Its width.
        found_w: u32,
        /// Its height.
        found_h: u32,
        /// The expected side.
        want: u32,
    },
    /// A line of a labels CSV is not a label.
    #[error("{path}:{line}: {reason}")]
    Label {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A line of a scans file is not a labelled scan.
    #[error("{path}:{line}: not a labelled scan: {reason}")]
    Scan {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A scan's row lines do not describe a corridor.
    #[error("scan {id}: {reason}")]
    Rows {
        /// The scan.
        id: String,
        /// What is wrong with its rows.
        reason: String,
    },
    /// A setting is out of range.
    #[error(transparent)]
    Settings(#[from] phantom_core::SettingsError),
}

impl PerceptionError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
