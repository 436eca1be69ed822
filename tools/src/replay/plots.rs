//! The report's pictures (PNG, `plotters` bitmap backend) and `report.html` that shows them.
//!
//! Text needs a TrueType font: `plotters`' `ab_glyph` backend takes the font's bytes, read
//! once from the usual system locations (DejaVu Sans, Liberation Sans); without one the plots
//! are not drawn and the report says so.
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use super::engine::ReplayOutcome;
use super::report::{Histogram, Report, Timing};

/// A plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No usable font on this machine.
    #[error("no TrueType font found (looked for {0}); plots skipped")]
    NoFont(String),
    /// Drawing or encoding failed.
    #[error("{path}: {detail}")]
    Draw {
        /// The PNG.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
}

const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system font for the plots' text (once per process).
pub fn ensure_font() -> Result<(), PlotError> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let ok = *FONT.get_or_init(|| {
        FONTS.iter().any(|p| {
            std::fs::read(p).is_ok_and(|bytes| {
                // plotters keeps the font for the process's life: leaking one file is that.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
        })
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::NoFont(FONTS.join(", ")))
    }
}

fn err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |detail| PlotError::Draw {
        path: path.to_owned(),
        detail,
    }
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// Replayed vs recorded series over time.
fn time_series(
    path: &Path,
    title: &str,
    y_desc: &str,
    replayed: &[(f64, f64)],
    recorded: &[(f64, f64)],
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (1000, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (x0, x1) = bounds(replayed.iter().chain(recorded).map(|p| p.0));
    let (y0, y1) = bounds(replayed.iter().chain(recorded).map(|p| p.1));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("bag time (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(LineSeries::new(recorded.iter().copied(), &BLACK))
        .map_err(|x| e(x.to_string()))?
        .label("recorded")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(LineSeries::new(replayed.iter().copied(), &RED))
        .map_err(|x| e(x.to_string()))?
        .label("replayed")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

fn histogram(path: &Path, title: &str, h: &Histogram) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (600, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let total = |c: &[u64]| c.iter().sum::<u64>().max(1) as f64;
    let (tr, tc) = (total(&h.replayed), total(&h.recorded));
    let top = h
        .replayed
        .iter()
        .map(|&c| c as f64 / tr)
        .chain(h.recorded.iter().map(|&c| c as f64 / tc))
        .fold(0.0, f64::max)
        .max(1e-3)
        * 1.1;
    let (x0, x1) = (h.edges[0], h.edges[h.edges.len() - 1]);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, 0.0..top)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .y_desc("share of commands")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let bars = |counts: &[u64], total: f64, color: RGBColor, half: usize| {
        let edges = h.edges.clone();
        counts
            .iter()
            .enumerate()
            .map(move |(i, &c)| {
                let w = edges[i + 1] - edges[i];
                let a = edges[i] + w * 0.5 * half as f64;
                Rectangle::new([(a, 0.0), (a + w * 0.5, c as f64 / total)], color.filled())
            })
            .collect::<Vec<_>>()
    };
    chart
        .draw_series(bars(&h.recorded, tc, BLACK, 0))
        .map_err(|x| e(x.to_string()))?
        .label("recorded")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], BLACK.filled()));
    chart
        .draw_series(bars(&h.replayed, tr, RED, 1))
        .map_err(|x| e(x.to_string()))?
        .label("replayed")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RED.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

fn scatter(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    pts: &[(f64, f64)],
    line: bool,
) -> Result<(), PlotError> {
    let e = err(path);
    let root = BitMapBackend::new(path, (600, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (x0, x1) = bounds(pts.iter().map(|p| p.0));
    let (y0, y1) = bounds(pts.iter().map(|p| p.1));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    if line {
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), &BLUE))
            .map_err(|x| e(x.to_string()))?;
    } else {
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 2, BLUE.filled())))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Draws the PNGs into `dir`; returns their file names.
pub fn draw(dir: &Path, o: &ReplayOutcome, report: &Report) -> Result<Vec<String>, PlotError> {
    ensure_font()?;
    let t0 = o.span_ns.map_or(0, |s| s.0);
    let rel = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    let mut names = Vec::new();
    for (k, name, title, unit) in [
        (0, "v.png", "linear velocity v", "v (m/s)"),
        (1, "omega.png", "angular velocity ω", "ω (rad/s)"),
    ] {
        let rep: Vec<(f64, f64)> = o.ticks.iter().map(|t| (rel(t.t_ns), t.cmd[k])).collect();
        let rec: Vec<(f64, f64)> = o.recorded_cmds.iter().map(|c| (rel(c.0), c.1[k])).collect();
        time_series(&dir.join(name), title, unit, &rep, &rec)?;
        names.push(name.to_owned());
    }
    histogram(&dir.join("hist_v.png"), "v (m/s)", &report.hist_v)?;
    histogram(&dir.join("hist_omega.png"), "ω (rad/s)", &report.hist_omega)?;
    names.extend(["hist_v.png".to_owned(), "hist_omega.png".to_owned()]);
    if !o.trajectory.is_empty() {
        let pts: Vec<(f64, f64)> = o.trajectory.iter().map(|p| (p.1, p.2)).collect();
        scatter(
            &dir.join("trajectory.png"),
            "odometry trajectory",
            "x (m)",
            "y (m)",
            &pts,
            true,
        )?;
        names.push("trajectory.png".to_owned());
    }
    let compute: Vec<(f64, f64)> = o
        .ticks
        .iter()
        .zip(&o.compute_ns)
        .map(|(t, &c)| (rel(t.t_ns), c as f64 * 1e-6))
        .collect();
    scatter(
        &dir.join("compute.png"),
        "compute per cycle (wall clock)",
        "bag time (s)",
        "ms",
        &compute,
        false,
    )?;
    names.push("compute.png".to_owned());
    Ok(names)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// `report.html`: the key numbers, the pictures, and the JSON.
pub fn html(report: &Report, timing: &Timing, images: &[String], note: Option<&str>) -> String {
    let f = |x: Option<f64>| x.map_or("–".to_owned(), |v| format!("{v:.4}"));
    let a = report.agreement.as_ref();
    let rows = [
        ("bag", esc(&report.bag)),
        ("node", esc(&report.node)),
        (
            "ticks / bag seconds",
            format!("{} / {:.2} s", report.ticks, report.bag_s),
        ),
        (
            "tick schedule",
            esc(&serde_json::to_string(&report.schedule).unwrap_or_default()),
        ),
        (
            "pairs with recorded cmd_vel",
            a.map_or("0".into(), |a| a.pairs.to_string()),
        ),
        ("RMSE v (m/s)", f(a.map(|a| a.rmse_v_m_s))),
        ("RMSE ω (rad/s)", f(a.map(|a| a.rmse_omega_rad_s))),
        (
            "correlation v / ω",
            format!(
                "{} / {}",
                f(a.and_then(|a| a.corr_v)),
                f(a.and_then(|a| a.corr_omega))
            ),
        ),
        (
            "bit-identical commands",
            a.map_or("–".into(), |a| a.identical.to_string()),
        ),
        (
            "off-recording rate",
            f(report.off_recording.as_ref().map(|o| o.rate)),
        ),
        (
            "zeroed ticks (stale / non-finite)",
            report.zeroed_ticks.to_string(),
        ),
        ("input errors", report.input_errors.to_string()),
        (
            "compute per cycle p50 / p99 (ms)",
            format!("{:.3} / {:.3}", timing.p50_ms, timing.p99_ms),
        ),
        (
            "real-time factor",
            format!("{:.1}×", timing.realtime_factor),
        ),
        ("damage", esc(&report.damage.join("; "))),
    ];
    let mut s = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>Phantom replay report</title>\
         <style>body{font-family:sans-serif;margin:2em}td{padding:2px 12px}img{max-width:100%;margin:6px 0}</style>\
         </head><body><h1>Phantom replay report</h1><table>",
    );
    for (k, v) in rows {
        s.push_str(&format!("<tr><td>{k}</td><td>{v}</td></tr>"));
    }
    s.push_str("</table>");
    if let Some(n) = note {
        s.push_str(&format!("<p><b>{}</b></p>", esc(n)));
    }
    for i in images {
        s.push_str(&format!("<div><img src=\"{i}\" alt=\"{i}\"></div>"));
    }
    s.push_str(
        "<p>Numbers: <a href=\"report.json\">report.json</a> (deterministic), \
         <a href=\"timing.json\">timing.json</a> (wall clock).</p></body></html>\n",
    );
    s
}
