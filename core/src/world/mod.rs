//! The field the twin drives in: crop rows and obstacles as vertical cylinders, a 2D
//! multi-channel LiDAR emulation whose points go through the same
//! [`GridBuilder`](crate::grid::GridBuilder) as a real cloud, the robot footprint's collision
//! check, and goal regions (end of row, next row).
//!
//! Frames: the world frame is the twin's (x, y, θ); a [`Field`] is laid out in its own field
//! frame (rows along +x from x = 0, stacked along +y) placed in the world by
//! [`FieldSettings::pose`]. z is up from the ground in both.
mod circle;
mod field;
mod footprint;
mod goal;
mod index;
mod lidar;
pub mod row_change_path;

pub use circle::Circle;
pub use field::{Field, FieldSettings, ObstacleSettings, Pose2};
pub use footprint::Footprint;
pub use goal::GoalRegion;
pub use index::{CircleColumns, CircleIndex};
pub use lidar::{LidarChannel, LidarEmulator, LidarSettings, MAX_LIDAR_CHANNELS};
pub use row_change_path::{row_change_path, RowChangePath};
