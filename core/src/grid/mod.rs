//! Robot-centric, multi-channel 2D occupancy grid from a 3D lidar scan.
//!
//! A [`GridBuilder`] turns one scan (a Livox `PointCloud2`, or plain points from the
//! simulator) into a [`BandGrid`]: for each height band `[z_min, z_max)` of
//! [`GridSettings::height_bands_m`], the number of returns per cell of a `cells_x × cells_y`
//! grid of side `resolution_m`, in a frame with base_link's origin and heading but z along
//! gravity ([`Levelling`], from the IMU). The grid exports as `nav_msgs/OccupancyGrid` for
//! `/phantom/grid` and as a flat f32 `[bands, cells_y, cells_x]` observation for the policy.
mod band_grid;
mod builder;
mod error;
mod levelling;
mod settings;

pub use band_grid::{BandGrid, BuildStats, Channel};
pub use builder::GridBuilder;
pub use error::GridError;
pub use levelling::Levelling;
pub use settings::{BoxFilter, Extrinsic, GridSettings, MAX_CELLS_PER_SIDE, MAX_HEIGHT_BANDS};

#[cfg(test)]
mod tests;
