//! `phantom-train perception-eval`: steering agreement on labelled real scans, one table.
//!
//! Per scan, the labelled correction c = −heading − atan(offset / 1 m) ([`RowGeometry`]) and
//! each method's steer s: the model's ω (rad/s) from the node's command path (policy output
//! before the safety filter: each scan is judged alone, so the rate limits' ramp from the last
//! command would only blur it), the centroid heuristic's and the line fit's turn toward the
//! centre line (rad; [`super::heuristics`]). Reported per method:
//! - agreement: share of scans with sign(s) = sign(c) (no steer, or s = 0, disagrees), overall,
//!   per |heading| bin (< 0.15, 0.15–0.3, 0.3–0.5, ≥ 0.5 rad) and per side of the needed turn;
//! - mean s against mean c (a left bias shows as mean s > 0 where mean c ≤ 0), and their
//!   Pearson correlation;
//! - mirror error |s(scan) + s(mirrored scan)|, median and p95 (a symmetric method gives 0);
//! - for methods that estimate the rows (the line fit), |heading error| and |offset error|,
//!   median and p90.
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Parser;
use phantom_core::safety::SafetySettings;
use phantom_policy::{read_contract, CommandPath, ObservationSpec, Policy, PolicyConfig, Task};
use serde::Serialize;

use super::heuristics::{centroid_steer, fit_rows, occupied_cells, LineFitSettings};
use super::project::{node_grid_settings, ScanProjector};
use super::scan::{read_jsonl, LabelledScan, RowGeometry, Split};

/// `perception-eval`: steering agreement of a model and the heuristics on labelled scans.
#[derive(Debug, Clone, Parser)]
pub struct PerceptionEvalArgs {
    /// Labelled scans: a JSON Lines file (`perception-scans --out`) or a folder of them.
    #[arg(long)]
    pub scans: PathBuf,
    /// Under-canopy model folder (encoder.onnx + decoder.onnx).
    #[arg(long, default_value = "models/under_canopy")]
    pub model: PathBuf,
    /// Only the scans of this split (default: all).
    #[arg(long, value_enum)]
    pub split: Option<Split>,
    /// At most this many scans (in file order; 0: all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Print the report as JSON instead of the table.
    #[arg(long, default_value_t = false)]
    pub json: bool,
}

/// Agreement on a subset: agreeing scans and scans.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Agreement {
    /// Scans whose steer has the correction's sign.
    pub agree: usize,
    /// Scans in the subset.
    pub n: usize,
}

impl Agreement {
    /// agree / n (NaN on an empty subset).
    pub fn rate(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.agree as f64 / self.n as f64
        }
    }
}

/// Upper edges of the |heading| bins, rad (the last bin is open).
pub const HEADING_BINS_RAD: [f64; 3] = [0.15, 0.3, 0.5];

/// One method's figures (module docs).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MethodReport {
    /// Its name.
    pub method: String,
    /// Unit of its steer.
    pub steer_unit: String,
    /// All scans.
    pub overall: Agreement,
    /// Per |heading| bin: < 0.15, 0.15–0.3, 0.3–0.5, ≥ 0.5 rad.
    pub by_heading: [Agreement; 4],
    /// Scans that need a right turn (c < 0).
    pub right_needed: Agreement,
    /// Scans that need a left turn (c > 0).
    pub left_needed: Agreement,
    /// Scans without a steer (a heuristic that found no rows).
    pub no_steer: usize,
    /// Mean steer over the scans with one.
    pub mean_steer: f64,
    /// Mean correction over the same scans, rad.
    pub mean_correction_rad: f64,
    /// Pearson correlation of steer and correction.
    pub correlation: f64,
    /// |s + s_mirrored|: median, p95 (scans where both exist).
    pub mirror_error: [f64; 2],
    /// |heading error|, rad: median, p90 (methods that estimate the rows).
    pub heading_error_rad: Option<[f64; 2]>,
    /// |offset error|, m: median, p90.
    pub offset_error_m: Option<[f64; 2]>,
}

/// A method's outputs on one scan and its mirror image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Steer on the scan.
    pub steer: Option<f64>,
    /// Steer on the mirrored scan.
    pub mirrored: Option<f64>,
    /// Its estimate of the rows, if it makes one.
    pub rows: Option<RowGeometry>,
}

/// The `q` quantile (nearest rank) of `xs`.
pub fn quantile(xs: &mut [f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(f64::total_cmp);
    let k = ((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len()) - 1;
    xs[k]
}

fn heading_bin(h: f64) -> usize {
    HEADING_BINS_RAD
        .iter()
        .position(|edge| h.abs() < *edge)
        .unwrap_or(HEADING_BINS_RAD.len())
}

/// The figures of `outcomes` against the labelled geometries `truth` (same order).
pub fn summarize(
    method: &str,
    steer_unit: &str,
    truth: &[RowGeometry],
    outcomes: &[Outcome],
) -> MethodReport {
    let mut r = MethodReport {
        method: method.into(),
        steer_unit: steer_unit.into(),
        ..MethodReport::default()
    };
    let (mut ss, mut cs) = (Vec::new(), Vec::new());
    let (mut mirror, mut dh, mut doff) = (Vec::new(), Vec::new(), Vec::new());
    for (g, o) in truth.iter().zip(outcomes) {
        let c = g.correction_rad();
        let agree = o.steer.is_some_and(|s| s != 0.0 && (s > 0.0) == (c > 0.0));
        let count = |a: &mut Agreement| {
            a.n += 1;
            a.agree += usize::from(agree);
        };
        count(&mut r.overall);
        count(&mut r.by_heading[heading_bin(g.heading_rad)]);
        if c < 0.0 {
            count(&mut r.right_needed);
        } else if c > 0.0 {
            count(&mut r.left_needed);
        }
        match o.steer {
            Some(s) => {
                ss.push(s);
                cs.push(c);
            }
            None => r.no_steer += 1,
        }
        if let (Some(a), Some(b)) = (o.steer, o.mirrored) {
            mirror.push((a + b).abs());
        }
        if let Some(est) = o.rows {
            dh.push((est.heading_rad - g.heading_rad).abs());
            doff.push((est.offset_m - g.offset_m).abs());
        }
    }
    let n = ss.len() as f64;
    r.mean_steer = ss.iter().sum::<f64>() / n;
    r.mean_correction_rad = cs.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (s, c) in ss.iter().zip(&cs) {
        let (a, b) = (s - r.mean_steer, c - r.mean_correction_rad);
        sxy += a * b;
        sxx += a * a;
        syy += b * b;
    }
    r.correlation = sxy / (sxx * syy).sqrt();
    r.mirror_error = [quantile(&mut mirror, 0.5), quantile(&mut mirror, 0.95)];
    if !dh.is_empty() {
        r.heading_error_rad = Some([quantile(&mut dh, 0.5), quantile(&mut dh, 0.9)]);
        r.offset_error_m = Some([quantile(&mut doff, 0.5), quantile(&mut doff, 0.9)]);
    }
    r
}

/// The report: the scans measured and one line per method.
#[derive(Debug, Clone, Serialize)]
pub struct PerceptionEvalReport {
    /// Scans measured.
    pub scans: usize,
    /// Where they came from.
    pub source: String,
    /// The model folder.
    pub model: String,
    /// Per method.
    pub methods: Vec<MethodReport>,
}

fn pct(a: &Agreement) -> String {
    if a.n == 0 {
        "—".into()
    } else {
        format!("{:.1} ({})", 100.0 * a.rate(), a.n)
    }
}

impl PerceptionEvalReport {
    /// The table (Markdown).
    pub fn table(&self) -> String {
        let mut t = format!(
            "{} scans of {}; agreement % (scans): sign of the steer = sign of −heading − \
             atan(offset / 1 m)\n\n",
            self.scans, self.source
        );
        t.push_str(
            "| method | all | \\|ψ\\|<0.15 | 0.15–0.3 | 0.3–0.5 | ≥0.5 | right turn needed | \
             left turn needed | no steer | mean steer | mean correction | corr | \
             mirror \\|s+s_m\\| p50 / p95 | heading err p50 / p90 | offset err p50 / p90 |\n",
        );
        t.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for m in &self.methods {
            let geo = |x: Option<[f64; 2]>, scale: f64, unit: &str| {
                x.map_or("—".into(), |[a, b]| {
                    format!("{:.1} / {:.1} {unit}", a * scale, b * scale)
                })
            };
            t.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:+.3} {} | {:+.3} rad | {:.2} | \
                 {:.3} / {:.3} | {} | {} |\n",
                m.method,
                pct(&m.overall),
                pct(&m.by_heading[0]),
                pct(&m.by_heading[1]),
                pct(&m.by_heading[2]),
                pct(&m.by_heading[3]),
                pct(&m.right_needed),
                pct(&m.left_needed),
                m.no_steer,
                m.mean_steer,
                m.steer_unit,
                m.mean_correction_rad,
                m.correlation,
                m.mirror_error[0],
                m.mirror_error[1],
                geo(m.heading_error_rad, 180.0 / std::f64::consts::PI, "°"),
                geo(m.offset_error_m, 100.0, "cm"),
            ));
        }
        t
    }
}

/// Reads `path`: a JSON Lines file, or every `*.jsonl` of a folder in name order.
pub fn load_scans(path: &Path) -> anyhow::Result<Vec<LabelledScan>> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("reading {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
            .collect();
        files.sort();
        let mut out = Vec::new();
        for f in files {
            out.extend(read_jsonl(&f)?);
        }
        Ok(out)
    } else {
        Ok(read_jsonl(path)?)
    }
}

/// The under-canopy model of `dir` as the node loads it, with the node's grid for it.
pub struct NodeModel {
    /// The policy.
    pub policy: Policy,
    /// The node's command path for it.
    pub path: CommandPath,
    /// The projector onto the node's grid.
    pub projector: ScanProjector,
}

impl std::fmt::Debug for NodeModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NodeModel").finish_non_exhaustive()
    }
}

impl NodeModel {
    /// Loads `dir`'s encoder and decoder against the contract the node would ask for.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let (enc, dec) = (dir.join("encoder.onnx"), dir.join("decoder.onnx"));
        let contract = read_contract(&enc).with_context(|| format!("{}", enc.display()))?;
        if contract.task != Some(Task::UNDER_CANOPY) {
            anyhow::bail!(
                "{} is a {:?} model, not an under-canopy one",
                enc.display(),
                contract.task
            );
        }
        let grid = node_grid_settings(&contract);
        let geometry = crate::tasks::grid_geometry(&grid);
        let obs = ObservationSpec::new(Task::UNDER_CANOPY, &geometry, contract.conditioned);
        let cfg = PolicyConfig {
            task: Task::UNDER_CANOPY,
            variant: contract.variant,
            conditioned: contract.conditioned,
            obs_dim: obs.len,
            obs_layout: obs.layout,
            obs_units: obs.units,
            grid: Some(geometry),
            grid_frame: Some(crate::tasks::grid_frame(&grid)),
            control_rate_hz: None,
            action_scale: None,
        };
        let policy = Policy::load(&enc, &dec, &cfg)?;
        let safety = SafetySettings {
            required_inputs: Vec::new(),
            ..SafetySettings::default()
        };
        let path = CommandPath::new(Task::UNDER_CANOPY, &geometry, contract.conditioned, safety)?;
        Ok(Self {
            policy,
            path,
            projector: ScanProjector::new(grid)?,
        })
    }

    /// The policy's ω (rad/s, before safety) on one scan, from a fresh command path.
    pub fn omega(&mut self, scan: &LabelledScan) -> anyhow::Result<f64> {
        self.path.reset();
        self.projector
            .project(scan, self.path.observation_mut().grid_mut())?;
        let (tick, err) = self.path.tick(&mut self.policy, true, 1_000_000_000);
        if let Some(e) = err {
            return Err(e).with_context(|| format!("scan {}", scan.id));
        }
        let out = tick
            .policy
            .with_context(|| format!("scan {}: the policy did not run", scan.id))?;
        Ok(f64::from(out.omega_rad_s))
    }
}

/// Runs the measure and prints the table (or JSON).
pub fn run(args: &PerceptionEvalArgs) -> anyhow::Result<PerceptionEvalReport> {
    let mut scans = load_scans(&args.scans)?;
    if let Some(split) = args.split {
        scans.retain(|s| s.split == split);
    }
    if args.limit > 0 {
        scans.truncate(args.limit);
    }
    anyhow::ensure!(!scans.is_empty(), "no scans in {}", args.scans.display());
    let report = measure(&scans, &args.model, &args.scans.display().to_string())?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{}", report.table());
    }
    Ok(report)
}

/// The figures of the model in `model_dir` and the heuristics on `scans`.
pub fn measure(
    scans: &[LabelledScan],
    model_dir: &Path,
    source: &str,
) -> anyhow::Result<PerceptionEvalReport> {
    let mut model = NodeModel::load(model_dir)?;
    let fit = LineFitSettings::default();
    let mut truth = Vec::with_capacity(scans.len());
    let (mut m, mut c, mut l) = (Vec::new(), Vec::new(), Vec::new());
    let mut obs = vec![0.0f32; model.projector.obs_len()];
    let grid = model.projector.settings().clone();
    for scan in scans {
        truth.push(scan.geometry()?);
        let mirror = scan.mirrored();
        m.push(Outcome {
            steer: Some(model.omega(scan)?),
            mirrored: Some(model.omega(&mirror)?),
            rows: None,
        });
        let mut heur = |s: &LabelledScan| -> anyhow::Result<(Option<f64>, Option<RowGeometry>)> {
            model.projector.project(s, &mut obs)?;
            let cells = occupied_cells(&obs, &grid);
            Ok((centroid_steer(&cells), fit_rows(&cells, &fit)))
        };
        let (cs, rows) = heur(scan)?;
        let (cs_m, rows_m) = heur(&mirror)?;
        c.push(Outcome {
            steer: cs,
            mirrored: cs_m,
            rows: None,
        });
        l.push(Outcome {
            steer: rows.map(|g| g.correction_rad()),
            mirrored: rows_m.map(|g| g.correction_rad()),
            rows,
        });
    }
    Ok(PerceptionEvalReport {
        scans: scans.len(),
        source: source.into(),
        model: model_dir.display().to_string(),
        methods: vec![
            summarize(
                &format!("model {}", model_dir.display()),
                "rad/s",
                &truth,
                &m,
            ),
            summarize("centroid of left vs right cells", "rad", &truth, &c),
            summarize("line fit (Hough + least squares)", "rad", &truth, &l),
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom(h: f64, o: f64) -> RowGeometry {
        RowGeometry {
            heading_rad: h,
            offset_m: o,
            spacing_m: 0.7,
        }
    }

    #[test]
    fn agreement_and_bias_in_closed_form() {
        // Corrections: −0.1 − atan(0) etc.
        let truth = [
            geom(0.1, 0.0),
            geom(-0.2, 0.0),
            geom(0.4, 0.0),
            geom(-0.6, 0.0),
        ];
        let o = |s: Option<f64>, m: Option<f64>| Outcome {
            steer: s,
            mirrored: m,
            rows: None,
        };
        let outs = [
            o(Some(-0.5), Some(0.5)), // agrees, symmetric
            o(Some(0.5), Some(-0.3)), // agrees, mirror error 0.2
            o(Some(0.5), Some(0.5)),  // disagrees (needs a right turn), mirror error 1.0
            o(None, None),            // no steer: disagrees
        ];
        let r = summarize("m", "rad/s", &truth, &outs);
        assert_eq!(r.overall, Agreement { agree: 2, n: 4 });
        assert_eq!(r.by_heading[0], Agreement { agree: 1, n: 1 });
        assert_eq!(r.by_heading[1], Agreement { agree: 1, n: 1 });
        assert_eq!(r.by_heading[2], Agreement { agree: 0, n: 1 });
        assert_eq!(r.by_heading[3], Agreement { agree: 0, n: 1 });
        assert_eq!(r.right_needed, Agreement { agree: 1, n: 2 });
        assert_eq!(r.left_needed, Agreement { agree: 1, n: 2 });
        assert_eq!(r.no_steer, 1);
        assert!((r.mean_steer - 0.5 / 3.0).abs() < 1e-12);
        assert!((r.mean_correction_rad - (-0.1 + 0.2 - 0.4) / 3.0).abs() < 1e-12);
        assert_eq!(r.mirror_error, [0.2, 1.0]);
        assert_eq!(r.heading_error_rad, None);
    }

    #[test]
    fn quantiles_are_nearest_rank() {
        let mut xs = vec![5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(quantile(&mut xs, 0.5), 3.0);
        assert_eq!(quantile(&mut xs, 0.9), 5.0);
        assert_eq!(quantile(&mut xs, 0.0), 1.0);
        assert!(quantile(&mut [], 0.5).is_nan());
    }
}
