//! Whole-field autonomy's decisions: which controller drives (the under-canopy policy in a
//! row, the row-change policy between rows, a scripted recovery, nothing), when a row ends,
//! when something has gone wrong, and when to wait for a person. Pure and time-injected: the
//! field node, its replay and the twin's field drive run the same [`FieldMission`].
//!
//! One detector per file, each a small state type with an `update` and its unit tests:
//! [`stems`] (what the grid says about the rows), [`row_end`], [`stuck`], [`proximity`],
//! [`lost_row`], [`ood_streak`]; [`mission`] is the phase machine over them.
pub mod lost_row;
pub mod mission;
pub mod ood_streak;
pub mod proximity;
pub mod row_end;
pub mod settings;
pub mod stems;
pub mod stuck;

pub use mission::{
    Drive, Failure, FieldMission, FieldStatus, Intervention, MissionEvent, MissionInput,
    MissionStep, Phase, RouteStart,
};
pub use settings::FieldMissionSettings;
pub use stems::StemView;

#[cfg(test)]
mod tests;
