//! The field mission's settings (`field:` in the field node's params file), one struct per
//! detector, each with its defaults and a `validate()` naming the bad field.
use serde::{Deserialize, Serialize};

use crate::expert::TurnDirection;
use crate::settings_error::{nonnegative_finite as non_negative, positive_finite, SettingsError};

/// Where stems are looked for in the grid, and what counts as too close.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StemViewSettings {
    /// A row's stems lie this far to either side of the robot, [min, max] in |y|, m (the rows
    /// of a 0.70–0.82 m field are 0.35–0.41 m from the corridor's centre line).
    pub strip_m: [f64; 2],
    /// Hits a cell needs (in any band) to count as a stem.
    pub min_hits: u16,
    /// Robot body half-length (x) and half-width (y), m (TerraSentia: 0.51 × 0.35 m).
    pub half_extent_m: [f64; 2],
    /// Too close, m: in a row, a fitted row line within this of the body's side; in the
    /// headland turn, any occupied cell whose centre is within this of the body.
    pub margin_m: f64,
}

impl Default for StemViewSettings {
    fn default() -> Self {
        Self {
            strip_m: [0.15, 0.7],
            min_hits: 1,
            half_extent_m: [0.255, 0.175],
            margin_m: 0.05,
        }
    }
}

/// Row end: the grid's cells ahead free of stems, after a minimum of odometry in the row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RowEndSettings {
    /// The row has ended when the strips ahead of the farthest stem are free over this
    /// distance up to the grid's front edge, m (the grid sees 1.5 m ahead: with 1.2 the
    /// hand-over comes with the last stems at most 0.3 m ahead, and a gap in both rows must
    /// be longer than 1.2 m to look like an end).
    pub free_m: f64,
    /// Odometry distance driven in the row before a row end is believed, m (gaps in both
    /// rows at once look like a row end).
    pub min_row_m: f64,
    /// Consecutive ticks the row end must be seen.
    pub confirm_ticks: u32,
    /// After the first row: odometry driven in a row before its end is believed, as a share
    /// of the first row's length (the rows of a field are about equally long; 0: off).
    pub min_share_of_first_row: f64,
}

impl Default for RowEndSettings {
    fn default() -> Self {
        Self {
            free_m: 1.2,
            min_row_m: 2.0,
            confirm_ticks: 2,
            min_share_of_first_row: 0.7,
        }
    }
}

/// Stuck: motion commanded, none measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StuckSettings {
    /// Over this window, s.
    pub window_s: f64,
    /// Every command in the window at least this fast, |v| m/s.
    pub min_cmd_v_m_s: f64,
    /// And the robot moved less than this, m.
    pub min_motion_m: f64,
}

impl Default for StuckSettings {
    fn default() -> Self {
        Self {
            window_s: 3.0,
            min_cmd_v_m_s: 0.1,
            min_motion_m: 0.05,
        }
    }
}

/// Repeated proximity to stems.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProximitySettings {
    /// Ticks too close to the stems ([`StemViewSettings::margin_m`]) ...
    pub max_ticks: u32,
    /// ... within this window, s.
    pub window_s: f64,
}

impl Default for ProximitySettings {
    fn default() -> Self {
        Self {
            max_ticks: 20,
            window_s: 10.0,
        }
    }
}

/// Everything else the mission watches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WatchSettings {
    /// Lost row: no stems on either side over this much odometry in a row, m.
    pub lost_row_m: f64,
    /// Out-of-distribution commands in a row that fail the phase (0: never).
    pub max_ood_streak: u32,
    /// Stale or missing inputs: the robot holds still this long, then waits for a person, s.
    pub stale_wait_s: f64,
    /// Row change: failed after this long, s.
    pub row_change_timeout_s: f64,
    /// Row change: failed when this far from its route, m (training ends an episode at 1.0).
    pub row_change_stray_m: f64,
    /// Row change: done within this of its goal (the route's last waypoint), m (the task's
    /// goal disk: 0.4).
    pub row_change_done_m: f64,
    /// Row change: this far past the next row's mouth, a robot more than half a row spacing
    /// off that row's centre line has entered another row, m (0: not watched). Straying
    /// (`row_change_stray_m`) does not see it: the row beside is only one spacing (< 1 m)
    /// from the route.
    pub row_change_wrong_row_past_m: f64,
    /// Row change done: when facing the new row's centre line (`recovery.recentre_lookahead_m`
    /// ahead) is more than this turn away, turn in place to it before the under-canopy policy
    /// drives, rad.
    pub entry_align_rad: f64,
}

impl Default for WatchSettings {
    fn default() -> Self {
        Self {
            lost_row_m: 1.5,
            max_ood_streak: 10,
            stale_wait_s: 5.0,
            row_change_timeout_s: 40.0,
            row_change_stray_m: 1.0,
            row_change_done_m: 0.4,
            row_change_wrong_row_past_m: 0.3,
            entry_align_rad: 0.15,
        }
    }
}

/// The one recovery tried before waiting for a person: back off, re-align, retry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecoverySettings {
    /// Back off this far (straight back), m.
    pub backoff_m: f64,
    /// At this speed, m/s (positive; driven backwards).
    pub backoff_v_m_s: f64,
    /// In a row: turn in place at this rate toward the corridor's centre line
    /// `recentre_lookahead_m` ahead (along the rows as the grid sees them), rad/s.
    pub realign_omega_rad_s: f64,
    /// The re-centring aims at the centre line this far ahead, m.
    pub recentre_lookahead_m: f64,
    /// Aligned within this, rad.
    pub realign_tolerance_rad: f64,
    /// Each recovery step gives up (and the next starts) after this long, s.
    pub step_timeout_s: f64,
    /// A failure within this much odometry after the retry ends in a wait for a person; past
    /// it the recovery is available again, m.
    pub clear_after_m: f64,
}

impl Default for RecoverySettings {
    fn default() -> Self {
        Self {
            backoff_m: 0.3,
            backoff_v_m_s: 0.15,
            realign_omega_rad_s: 0.4,
            recentre_lookahead_m: 1.0,
            realign_tolerance_rad: 0.05,
            step_timeout_s: 5.0,
            clear_after_m: 3.0,
        }
    }
}

/// The field mission (`field:` in the field node's params).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldMissionSettings {
    /// Rows (corridors) to drive, ≥ 1: the mission stops at the end of the last one.
    pub rows: u32,
    /// Side of the first row change (`left` | `right`); the turns alternate from it.
    pub first_turn: TurnDirection,
    /// Rows skipped at each turn (0: the neighbour row).
    pub skip: u32,
    /// Where stems are looked for.
    pub stems: StemViewSettings,
    /// Row end detection.
    pub row_end: RowEndSettings,
    /// Stuck detection.
    pub stuck: StuckSettings,
    /// Repeated proximity to stems.
    pub proximity: ProximitySettings,
    /// Lost row, OOD streak, stale inputs, row-change limits.
    pub watch: WatchSettings,
    /// The recovery.
    pub recovery: RecoverySettings,
}

impl Default for FieldMissionSettings {
    fn default() -> Self {
        Self {
            rows: 3,
            first_turn: TurnDirection::Left,
            skip: 0,
            stems: StemViewSettings::default(),
            row_end: RowEndSettings::default(),
            stuck: StuckSettings::default(),
            proximity: ProximitySettings::default(),
            watch: WatchSettings::default(),
            recovery: RecoverySettings::default(),
        }
    }
}

impl FieldMissionSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if !(1..=10_000).contains(&self.rows) {
            return Err(SettingsError::new(
                "rows",
                format!("must be in 1..=10000, found {}", self.rows),
            ));
        }
        if self.skip > 100 {
            return Err(SettingsError::new(
                "skip",
                format!("must be at most 100, found {}", self.skip),
            ));
        }
        let s = &self.stems;
        if !(s.strip_m[0].is_finite() && s.strip_m[1].is_finite())
            || s.strip_m[0] < 0.0
            || s.strip_m[0] >= s.strip_m[1]
        {
            return Err(SettingsError::new(
                "stems.strip_m",
                format!(
                    "must be [min, max] with 0 <= min < max, found {:?}",
                    s.strip_m
                ),
            ));
        }
        positive_finite("stems.half_extent_m[0]", s.half_extent_m[0])?;
        positive_finite("stems.half_extent_m[1]", s.half_extent_m[1])?;
        non_negative("stems.margin_m", s.margin_m)?;
        positive_finite("row_end.free_m", self.row_end.free_m)?;
        non_negative("row_end.min_row_m", self.row_end.min_row_m)?;
        if !(0.0..=1.0).contains(&self.row_end.min_share_of_first_row) {
            return Err(SettingsError::new(
                "row_end.min_share_of_first_row",
                format!(
                    "must be in [0, 1], found {}",
                    self.row_end.min_share_of_first_row
                ),
            ));
        }
        if self.row_end.confirm_ticks == 0 {
            return Err(SettingsError::new("row_end.confirm_ticks", "must be ≥ 1"));
        }
        positive_finite("stuck.window_s", self.stuck.window_s)?;
        non_negative("stuck.min_cmd_v_m_s", self.stuck.min_cmd_v_m_s)?;
        positive_finite("stuck.min_motion_m", self.stuck.min_motion_m)?;
        if self.proximity.max_ticks == 0 {
            return Err(SettingsError::new("proximity.max_ticks", "must be ≥ 1"));
        }
        positive_finite("proximity.window_s", self.proximity.window_s)?;
        let w = &self.watch;
        positive_finite("watch.lost_row_m", w.lost_row_m)?;
        positive_finite("watch.stale_wait_s", w.stale_wait_s)?;
        positive_finite("watch.row_change_timeout_s", w.row_change_timeout_s)?;
        positive_finite("watch.row_change_stray_m", w.row_change_stray_m)?;
        positive_finite("watch.row_change_done_m", w.row_change_done_m)?;
        non_negative(
            "watch.row_change_wrong_row_past_m",
            w.row_change_wrong_row_past_m,
        )?;
        positive_finite("watch.entry_align_rad", w.entry_align_rad)?;
        let r = &self.recovery;
        non_negative("recovery.backoff_m", r.backoff_m)?;
        positive_finite("recovery.backoff_v_m_s", r.backoff_v_m_s)?;
        positive_finite("recovery.realign_omega_rad_s", r.realign_omega_rad_s)?;
        positive_finite("recovery.realign_tolerance_rad", r.realign_tolerance_rad)?;
        positive_finite("recovery.recentre_lookahead_m", r.recentre_lookahead_m)?;
        positive_finite("recovery.step_timeout_s", r.step_timeout_s)?;
        non_negative("recovery.clear_after_m", r.clear_after_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_a_bad_field_is_named() {
        FieldMissionSettings::default().validate().expect("valid");
        let bad_field = |s: FieldMissionSettings| s.validate().expect_err("refused").field;
        let s = FieldMissionSettings {
            rows: 0,
            ..FieldMissionSettings::default()
        };
        assert_eq!(bad_field(s), "rows");
        let mut s = FieldMissionSettings::default();
        s.stems.strip_m = [0.5, 0.2];
        assert_eq!(bad_field(s), "stems.strip_m");
        let mut s = FieldMissionSettings::default();
        s.recovery.backoff_v_m_s = f64::NAN;
        assert_eq!(bad_field(s), "recovery.backoff_v_m_s");
    }
}
