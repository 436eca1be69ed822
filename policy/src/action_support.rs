//! The one out-of-distribution measure of a policy's commands: how far a command (v, ω) lies
//! from the Stage I experts' own actions. The field node judges each policy command by it live,
//! `phantom eval` reports its rate, and Stage I computes the threshold a model folder ships
//! (`ood_support.json`).
//!
//! Definition: divide both axes by the action scale (s_v, s_ω); the distance of a command is
//! the distance to its [`OOD_K`]-th nearest expert action; a command is out of distribution when
//! that exceeds the threshold, the 99th percentile of the experts' own such distances (each
//! leaving itself out). Why the k-th and not the nearest: a lone expert action (a transient, a
//! recovery) does not make its neighbourhood "in distribution"; the thesis states its bound on
//! this k-NN distance.
use std::path::{Path, PathBuf};

/// The k of the k-NN distance.
pub const OOD_K: usize = 5;

/// The file a model folder carries its support in.
pub const SUPPORT_FILE: &str = "ood_support.json";

/// A support file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SupportError {
    /// The file exists but cannot be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a support (JSON of the wrong shape).
    #[error("parsing {path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// The numbers cannot define the measure.
    #[error(
        "{path}: needs a positive action scale, a finite threshold and at least {OOD_K} finite \
         expert actions"
    )]
    Invalid {
        /// The file.
        path: PathBuf,
    },
    /// Writing the file failed.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// A model's expert action support.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActionSupport {
    /// Axis scale (s_v, s_ω).
    pub action_scale: [f32; 2],
    /// Expert actions, physical units.
    pub expert_actions: Vec<[f32; 2]>,
    /// k-NN distance threshold, scaled units.
    pub threshold: f32,
}

impl ActionSupport {
    /// The support of `expert_actions` on axes scaled by `action_scale`, with its threshold
    /// ([`ood_threshold`]).
    pub fn of(expert_actions: Vec<[f32; 2]>, action_scale: [f32; 2]) -> Self {
        let threshold = ood_threshold(&expert_actions, action_scale);
        Self {
            action_scale,
            expert_actions,
            threshold,
        }
    }

    /// Reads `dir/ood_support.json`; `None` when the model has none (then nothing is judged).
    pub fn load(dir: &Path) -> Result<Option<Self>, SupportError> {
        let path = dir.join(SUPPORT_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(SupportError::Read { path, source }),
        };
        let s: Self = match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(source) => return Err(SupportError::Parse { path, source }),
        };
        let finite = s.action_scale.iter().all(|x| x.is_finite() && *x > 0.0)
            && s.threshold.is_finite()
            && s.expert_actions.len() >= OOD_K
            && s.expert_actions.iter().flatten().all(|x| x.is_finite());
        if !finite {
            return Err(SupportError::Invalid { path });
        }
        Ok(Some(s))
    }

    /// Writes `dir/ood_support.json`.
    pub fn save(&self, dir: &Path) -> Result<(), SupportError> {
        let path = dir.join(SUPPORT_FILE);
        // Serialising plain numbers and a vector cannot fail; the write can.
        let text = serde_json::to_string(self).map_err(|e| SupportError::Write {
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
        std::fs::write(&path, text).map_err(|source| SupportError::Write { path, source })
    }

    /// Distance from `a` to its [`OOD_K`]-th nearest expert action, scaled units.
    pub fn kth_distance(&self, a: [f32; 2]) -> f32 {
        knn_distance(&self.expert_actions, self.action_scale, a, false)
    }

    /// Whether the policy's (v, ω), in its own frame, is outside the support.
    pub fn is_ood(&self, a: [f32; 2]) -> bool {
        beyond(self.kth_distance(a), self.threshold)
    }
}

/// Whether a k-NN distance is out of distribution at `threshold`. A NaN distance (from a
/// non-finite command) is out too: a command the measure cannot place is not in the support.
pub fn beyond(distance: f32, threshold: f32) -> bool {
    distance
        .partial_cmp(&threshold)
        .is_none_or(|o| o == std::cmp::Ordering::Greater)
}

/// The distance from `a` to its [`OOD_K`]-th nearest point of `support`, both axes divided by
/// `scale`. `skip_self` leaves out one exact match (a support point's distance to the others).
/// Infinite when the support has fewer than [`OOD_K`] points.
pub fn knn_distance(support: &[[f32; 2]], scale: [f32; 2], a: [f32; 2], skip_self: bool) -> f32 {
    // The OOD_K smallest distances so far, ascending.
    let mut nearest = [f32::INFINITY; OOD_K];
    let mut skipped = !skip_self;
    for e in support {
        let d = ((e[0] - a[0]) / scale[0]).hypot((e[1] - a[1]) / scale[1]);
        if !skipped && d == 0.0 {
            skipped = true;
            continue;
        }
        if d < nearest[OOD_K - 1] {
            let at = nearest.partition_point(|x| *x <= d);
            nearest.copy_within(at..OOD_K - 1, at + 1);
            nearest[at] = d;
        }
    }
    nearest[OOD_K - 1]
}

/// The OOD threshold of a support: the 99th percentile of its points' own k-NN distances
/// (each leaving itself out); 0 for an empty support.
pub fn ood_threshold(support: &[[f32; 2]], scale: [f32; 2]) -> f32 {
    let mut d: Vec<f32> = support
        .iter()
        .map(|a| knn_distance(support, scale, *a, true))
        .collect();
    d.sort_by(f32::total_cmp);
    d.get(((d.len() as f64) * 0.99) as usize)
        .copied()
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kth_neighbour_decides_and_a_far_or_nan_command_is_out() {
        let s = ActionSupport {
            action_scale: [1.0, 2.0],
            expert_actions: (0..10).map(|i| [0.1 * i as f32, 0.0]).collect(),
            threshold: 0.25,
        };
        // At 0.45: neighbours 0.05, 0.05, 0.15, 0.15, 0.25 away.
        assert!((s.kth_distance([0.45, 0.0]) - 0.25).abs() < 1e-6);
        assert!(!s.is_ood([0.45, 0.0]));
        // ω is scaled by 2: 0.6 rad/s off is 0.3 scaled, beyond the threshold.
        assert!(s.is_ood([0.45, 0.6]));
        assert!(s.is_ood([f32::NAN, 0.0]));
        // The bundled row-change model's support loads.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/row_change_vq");
        let s = ActionSupport::load(&dir).expect("valid").expect("present");
        assert_eq!(s.expert_actions.len(), 3125);
        assert!(!s.is_ood(s.expert_actions[0]));
        assert!(ActionSupport::load(Path::new("/nonexistent"))
            .expect("absent")
            .is_none());
    }

    #[test]
    fn a_point_leaves_only_itself_out_and_the_threshold_is_the_99th_percentile() {
        // Points on a line 0.1 apart, one duplicated: the duplicate is a neighbour at 0.
        let mut pts: Vec<[f32; 2]> = (0..1000).map(|i| [0.1 * i as f32, 0.0]).collect();
        pts.push([0.0, 0.0]);
        // [0, 0] without itself: its twin at 0, then 0.1, 0.2, 0.3, 0.4.
        let d = knn_distance(&pts, [1.0, 1.0], [0.0, 0.0], true);
        assert!((d - 0.4).abs() < 1e-6, "{d}");
        // Not skipping: 0, 0, 0.1, 0.2, 0.3.
        let d = knn_distance(&pts, [1.0, 1.0], [0.0, 0.0], false);
        assert!((d - 0.3).abs() < 1e-6, "{d}");
        // Inside the line every point's 5th neighbour is 0.3 away (±0.1, ±0.2, 0.3); only the
        // four at the ends are farther (0.4, 0.5), under 1% of the points.
        let t = ood_threshold(&pts, [1.0, 1.0]);
        assert!((t - 0.3).abs() < 1e-4, "{t}");
        assert!(knn_distance(&pts[..3], [1.0, 1.0], [0.0, 0.0], false).is_infinite());
    }

    #[test]
    fn a_saved_support_loads_back_and_a_bad_one_is_named() {
        let dir = tempfile::tempdir().expect("tmp");
        let s = ActionSupport::of((0..8).map(|i| [0.1 * i as f32, 0.5]).collect(), [1.0, 1.0]);
        s.save(dir.path()).expect("save");
        assert_eq!(ActionSupport::load(dir.path()).expect("load"), Some(s));
        std::fs::write(
            dir.path().join(SUPPORT_FILE),
            "{\"action_scale\": [0, 1], \"expert_actions\": [], \"threshold\": 1}",
        )
        .expect("write");
        let e = ActionSupport::load(dir.path()).expect_err("invalid");
        assert!(matches!(e, SupportError::Invalid { .. }), "{e}");
    }
}
