//! The off-recording rate: how many replayed commands lie outside the recorded commands' own
//! spread. Not the models' OOD measure (that is `phantom_policy::action_support`, a k = 5
//! distance to the Stage I experts' actions): this one compares a replay with its bag, by the
//! nearest recorded command (k = 1), so it needs nothing but the bag.
//!
//! Definition: scale (v, ω) by the safety limits (so both axes run over [-1, 1]); for every
//! recorded command take the distance to its nearest *other* recorded command; the threshold is
//! the 99th percentile of those distances (how far apart the recorded behaviour gets inside its
//! own support). A replayed command is off the recording when its nearest recorded command is
//! farther than that. Why this: it needs no model of the data, adapts to how densely the
//! recorded commands cover the action space, and the 1% of recorded points that are themselves
//! isolated do not widen the support; the replayed rate of a policy that does what was recorded
//! is then about 1%, and a policy acting where the recording never went scores near 100%.

/// The off-recording result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OffRecordingRate {
    /// Share of replayed commands beyond the threshold, 0..1.
    pub rate: f64,
    /// The threshold, in normalised (v, ω) units.
    pub threshold: f64,
    /// Replayed commands tested.
    pub replayed: usize,
    /// Recorded commands forming the reference.
    pub recorded: usize,
}

/// Points sorted by x, searched outward from the query's x until |dx| exceeds the best.
struct Nn {
    pts: Vec<[f64; 2]>,
}

impl Nn {
    fn new(mut pts: Vec<[f64; 2]>) -> Self {
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        Self { pts }
    }

    /// Nearest distance to `q`, skipping the point at `skip` (the query itself).
    fn nearest(&self, q: [f64; 2], skip: Option<usize>) -> f64 {
        let start = self.pts.partition_point(|p| p[0] < q[0]);
        let mut best = f64::INFINITY;
        let d = |p: &[f64; 2]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        for (i, p) in self.pts.iter().enumerate().skip(start) {
            if p[0] - q[0] > best {
                break;
            }
            if Some(i) != skip {
                best = best.min(d(p));
            }
        }
        for i in (0..start).rev() {
            let p = &self.pts[i];
            if q[0] - p[0] > best {
                break;
            }
            if Some(i) != skip {
                best = best.min(d(p));
            }
        }
        best
    }
}

/// The off-recording rate of `replayed` against `recorded`, both (v, ω), scaled by `scale` (the limits).
/// `None` when there are fewer than two recorded commands or no replayed ones.
pub fn off_recording_rate(
    recorded: &[[f64; 2]],
    replayed: &[[f64; 2]],
    scale: [f64; 2],
) -> Option<OffRecordingRate> {
    let norm = |c: &[f64; 2]| [c[0] / scale[0], c[1] / scale[1]];
    let rec: Vec<[f64; 2]> = recorded
        .iter()
        .filter(|c| c[0].is_finite() && c[1].is_finite())
        .map(norm)
        .collect();
    let rep: Vec<[f64; 2]> = replayed
        .iter()
        .filter(|c| c[0].is_finite() && c[1].is_finite())
        .map(norm)
        .collect();
    if rec.len() < 2 || rep.is_empty() {
        return None;
    }
    let nn = Nn::new(rec);
    let mut own: Vec<f64> = (0..nn.pts.len())
        .map(|i| nn.nearest(nn.pts[i], Some(i)))
        .collect();
    own.sort_by(f64::total_cmp);
    let k = ((own.len() as f64 * 0.99).ceil() as usize).clamp(1, own.len()) - 1;
    let threshold = own[k];
    let out = rep
        .iter()
        .filter(|&&q| nn.nearest(q, None) > threshold)
        .count();
    Some(OffRecordingRate {
        rate: out as f64 / rep.len() as f64,
        threshold,
        replayed: rep.len(),
        recorded: nn.pts.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaying_the_recorded_commands_is_on_the_recording_and_far_ones_are_not() {
        let rec: Vec<[f64; 2]> = (0..200)
            .map(|i| [0.5 + 0.001 * f64::from(i % 20), 0.01 * f64::from(i / 20)])
            .collect();
        let same = off_recording_rate(&rec, &rec, [1.2, 6.0]).expect("rate");
        assert_eq!(same.rate, 0.0);
        let far = vec![[-1.0, 5.0]; 10];
        let r = off_recording_rate(&rec, &far, [1.2, 6.0]).expect("rate");
        assert_eq!(r.rate, 1.0);
    }

    #[test]
    fn nearest_matches_brute_force() {
        let pts: Vec<[f64; 2]> = (0..50)
            .map(|i| {
                let x = f64::from(i);
                [(x * 0.37).sin(), (x * 1.3).cos()]
            })
            .collect();
        let nn = Nn::new(pts.clone());
        for q in [[0.1, 0.2], [-0.9, 0.9], [2.0, -2.0]] {
            let brute = pts
                .iter()
                .map(|p| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            assert_eq!(nn.nearest(q, None), brute);
        }
    }
}
