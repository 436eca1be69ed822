//! The experts' action support of a model (`ood_support.json` beside its ONNX files): the
//! Stage I demonstrations' (v, ω) and the k-NN distance beyond which a command is out of
//! distribution. The definition is `phantom eval`'s (`phantom_train::eval`): both axes divided
//! by the action scale, a command is OOD when its distance to its 5th-nearest expert action
//! exceeds the threshold (the 99th percentile of the experts' own such distances). The field
//! node judges each policy command by it, live, as the thesis' bound is stated.
use std::path::Path;

use anyhow::{anyhow, Context as _, Result};

/// The k of the k-NN distance (as `phantom eval`).
pub const OOD_K: usize = 5;

/// A model's expert action support.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct ActionSupport {
    /// Axis scale (s_v, s_ω).
    pub action_scale: [f32; 2],
    /// Expert actions, physical units.
    pub expert_actions: Vec<[f32; 2]>,
    /// k-NN distance threshold, scaled units.
    pub threshold: f32,
}

impl ActionSupport {
    /// Reads `dir/ood_support.json`; `None` when the model has none (then nothing is judged).
    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join("ood_support.json");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let s: Self =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let finite = s.action_scale.iter().all(|x| x.is_finite() && *x > 0.0)
            && s.threshold.is_finite()
            && s.expert_actions.len() >= OOD_K
            && s.expert_actions.iter().flatten().all(|x| x.is_finite());
        if !finite {
            return Err(anyhow!(
                "{}: needs a positive action scale, a finite threshold and at least {OOD_K} \
                 finite expert actions",
                path.display()
            ));
        }
        Ok(Some(s))
    }

    /// Distance from `a` to its [`OOD_K`]-th nearest expert action, scaled units.
    pub fn kth_distance(&self, a: [f32; 2]) -> f32 {
        let mut nearest = [f32::INFINITY; OOD_K];
        let [sv, sw] = self.action_scale;
        for e in &self.expert_actions {
            let d = ((e[0] - a[0]) / sv).hypot((e[1] - a[1]) / sw);
            if d < nearest[OOD_K - 1] {
                let at = nearest.partition_point(|x| *x <= d);
                nearest.copy_within(at..OOD_K - 1, at + 1);
                nearest[at] = d;
            }
        }
        nearest[OOD_K - 1]
    }

    /// Whether the policy's (v, ω), in its own frame, is outside the support.
    pub fn is_ood(&self, a: [f32; 2]) -> bool {
        // NaN (a non-finite command) is out too.
        self.kth_distance(a)
            .partial_cmp(&self.threshold)
            .is_none_or(|o| o == std::cmp::Ordering::Greater)
    }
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
}
