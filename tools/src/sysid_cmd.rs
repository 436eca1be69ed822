//! `phantom sysid BAG...`: fit the twin to recorded cmd_vel + odometry, find the missing
//! effects, and report before/after (the maths is `phantom_core::sysid`).
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use phantom_bag::{BagReader, Filter};
use phantom_core::sysid::fit::effects_of;
use phantom_core::sysid::simulate::{simulate, Window};
use phantom_core::sysid::{
    identify, identify_per_recording, CmdSample, GyroSample, OdomSample, Outcome, Recording,
    RecordingFit, SysidError, SysidSettings,
};
use phantom_core::twin::TwinParams;
use phantom_msgs::{Imu, Odometry, Twist, TwistStamped};
use plotters::prelude::*;
use serde::Serialize;

/// Arguments of `phantom sysid`.
#[derive(Debug, Args)]
pub struct SysidArgs {
    /// Bags (MCAP) with cmd_vel (Twist or TwistStamped) and odometry (nav_msgs/Odometry);
    /// an IMU (sensor_msgs/Imu) is used for ω when present.
    #[arg(required = true)]
    pub bags: Vec<PathBuf>,
    /// Write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the calibrated twin parameters here (`params/twin.yaml` layout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw predicted vs measured trajectories of a validation segment, before and after (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Start from this twin params file (its effects are fitted); default: the ideal unicycle.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Command topic (default: the first Twist/TwistStamped topic).
    #[arg(long)]
    pub cmd_topic: Option<String>,
    /// Odometry topic (default: the first Odometry topic).
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// IMU topic (default: the first Imu topic, if any).
    #[arg(long)]
    pub imu_topic: Option<String>,
    /// The bags are of systems that differ (one robot on several terrains): each bag selects
    /// its own effects, the union of them is fitted on each bag and on all, and the twin
    /// file's `uncertainty:` ranges span every bag's values (a randomization that covers every
    /// terrain). Without it the bags are pooled as one system.
    #[arg(long)]
    pub per_bag: bool,
    /// Write the chain refitted on each time span of the recording (the drift analysis,
    /// `SysidSettings::drift_windows` spans) as DIR/twin_window_<i>.yaml.
    #[arg(long, value_name = "DIR")]
    pub per_window: Option<PathBuf>,
    /// Bootstrap resamples behind each 95 % interval (0: no intervals).
    #[arg(long, default_value_t = SysidSettings::default().bootstrap_resamples)]
    pub bootstrap: usize,
}

fn stamp_ns(sec: i32, nanosec: u32, fallback: u64) -> u64 {
    if sec <= 0 && nanosec == 0 {
        return fallback;
    }
    (sec.max(0) as u64) * 1_000_000_000 + nanosec as u64
}

fn yaw(q: &phantom_msgs::Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

fn read_bag(path: &Path, a: &SysidArgs) -> Result<Recording> {
    let reader = BagReader::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut rec = Recording::default();
    let (mut cmd_t, mut odom_t, mut imu_t) = (
        a.cmd_topic.clone(),
        a.odom_topic.clone(),
        a.imu_topic.clone(),
    );
    for m in reader.messages(Filter::default())? {
        let m = m.with_context(|| format!("reading {}", path.display()))?;
        let ty = m.type_name().to_string();
        let topic = m.topic().to_string();
        let mine = |sel: &mut Option<String>| {
            if sel.is_none() {
                *sel = Some(topic.clone());
            }
            sel.as_deref() == Some(topic.as_str())
        };
        match ty.as_str() {
            "geometry_msgs/msg/Twist" if mine(&mut cmd_t) => {
                let t: Twist = m.decode()?;
                rec.cmd.push(CmdSample {
                    t_ns: m.log_time,
                    v_m_s: t.linear.x,
                    omega_rad_s: t.angular.z,
                });
            }
            "geometry_msgs/msg/TwistStamped" if mine(&mut cmd_t) => {
                let t: TwistStamped = m.decode()?;
                rec.cmd.push(CmdSample {
                    t_ns: m.log_time,
                    v_m_s: t.twist.linear.x,
                    omega_rad_s: t.twist.angular.z,
                });
            }
            "nav_msgs/msg/Odometry" if mine(&mut odom_t) => {
                let o: Odometry = m.decode()?;
                let s = o.header.stamp;
                rec.odom.push(OdomSample {
                    t_ns: stamp_ns(s.sec, s.nanosec, m.log_time),
                    x_m: o.pose.pose.position.x,
                    y_m: o.pose.pose.position.y,
                    theta_rad: yaw(&o.pose.pose.orientation),
                    v_m_s: o.twist.twist.linear.x,
                    vy_m_s: o.twist.twist.linear.y,
                    omega_rad_s: o.twist.twist.angular.z,
                });
            }
            "sensor_msgs/msg/Imu" if mine(&mut imu_t) => {
                let i: Imu = m.decode()?;
                let s = i.header.stamp;
                rec.gyro.push(GyroSample {
                    t_ns: stamp_ns(s.sec, s.nanosec, m.log_time),
                    omega_rad_s: i.angular_velocity.z,
                });
            }
            _ => {}
        }
    }
    Ok(rec)
}

#[derive(Serialize)]
struct ParamsFile<'a> {
    twin: RosParams<'a>,
}

#[derive(Serialize)]
struct RosParams<'a> {
    #[serde(rename = "ros__parameters")]
    ros_parameters: &'a TwinParams,
}

/// What sysid found, in words, on stderr: each effect with its evidence and what it likely is,
/// discovery, drift, dropped effects, intervals, each bag alone, the validation errors and
/// what is left unexplained.
fn print_report(a: &SysidArgs, out: &Outcome, fits: &[RecordingFit], settings: &SysidSettings) {
    let r = &out.report;
    let bag_name = |i: usize| {
        a.bags
            .get(i)
            .map_or(i.to_string(), |b| b.display().to_string())
    };
    for e in &r.effects {
        let by = if e.selected_by.is_empty() {
            String::new()
        } else {
            let bags: Vec<String> = e.selected_by.iter().map(|i| bag_name(*i)).collect();
            format!(
                "; selected alone by {}, Δ and errors on the first",
                bags.join(", ")
            )
        };
        eprintln!(
            "found {}: {:?} (Δ{} {:.1}; pose error {:.3} → {:.3} m{by})",
            e.name,
            e.params,
            e.evidence.criterion,
            e.evidence.delta_ic,
            e.evidence.error_before.pose_err,
            e.evidence.error_after.pose_err
        );
    }
    for e in r.effects.iter().filter(|e| e.says.is_some()) {
        eprintln!("{}: {}", e.name, e.says.as_deref().unwrap_or_default());
    }
    if let Some(d) = &r.discovery {
        let terms: Vec<String> = (d.selected.iter())
            .map(|(t, c)| format!("{t} {c:+.4}"))
            .collect();
        eprintln!(
            "discovery: the residual regressed on its terms selects {}; Δ{} {:+.1} on validation: {}",
            terms.join(", "),
            r.effects.first().map_or("ic", |e| e.evidence.criterion),
            d.delta_ic,
            if d.kept { "added as residual_terms" } else { "not kept" }
        );
    }
    if let Some(w) = &r.windowed {
        for d in &w.drift {
            eprintln!("drift: {}", d.text);
        }
        if w.drift.is_empty() {
            eprintln!(
                "drift: none over {} spans of the recording (every parameter's 95 % intervals overlap)",
                w.spans.len()
            );
        }
        if let Some(pw) = &w.piecewise {
            eprintln!(
                "drift: each span's twin on its span's held-out starts: pose error at {} s {:.3} m (the whole recording's twin {:.3} m, {} starts)",
                settings.horizon_s, pw.span_pose_err, pw.whole_pose_err, pw.starts
            );
        }
    }
    for d in &r.dropped {
        eprintln!(
            "dropped {}: no bag needs it beside the other bags' effects (Δ{} at most {:+.1}, on {})",
            d.name,
            r.effects.first().map_or("ic", |e| e.evidence.criterion),
            d.delta_ic,
            bag_name(d.recording)
        );
    }
    for e in &out.estimates {
        if let Some([lo, hi]) = e.estimate.ci95 {
            eprintln!(
                "{}.{}: {:.4}, 95 % [{lo:.4}, {hi:.4}] (block bootstrap, {} resamples)",
                e.candidate, e.param, e.estimate.value, settings.bootstrap_resamples
            );
        }
    }
    for (f, b) in fits.iter().zip(&r.per_bag) {
        eprintln!(
            "bag {} alone selects: {}; pose error {:.3} → {:.3} m with the union of all bags' effects",
            b.bag.as_deref().unwrap_or("?"),
            f.selected.join(", "),
            f.error_before.pose_err,
            f.error_after.pose_err
        );
        for e in &f.estimates {
            let ci = e
                .estimate
                .ci95
                .map(|[lo, hi]| format!(", 95 % [{lo:.4}, {hi:.4}]"))
                .unwrap_or_default();
            eprintln!(
                "bag {} alone: {}.{} {:.4}{ci}",
                b.bag.as_deref().unwrap_or("?"),
                e.candidate,
                e.param,
                e.estimate.value
            );
        }
    }
    eprintln!(
        "validation: v RMSE {:.4} → {:.4} m/s, ω RMSE {:.4} → {:.4} rad/s, pose error at 2 s {:.3} → {:.3} m; residual white: {}",
        r.error_before.v_rmse, r.error_after.v_rmse, r.error_before.w_rmse, r.error_after.w_rmse,
        r.error_before.pose_err, r.error_after.pose_err, r.residual_white
    );
    for u in &r.unexplained {
        eprintln!("unexplained: {}", u.text);
    }
}

/// The calibrated twin file (`--out`) and, with `--per-window`, one twin per time span.
fn write_twins(a: &SysidArgs, out: &Outcome, settings: &SysidSettings) -> Result<()> {
    let r = &out.report;
    if let Some(p) = &a.out {
        let body = serde_norway::to_string(&ParamsFile {
            twin: RosParams {
                ros_parameters: &out.params,
            },
        })?;
        let n = settings.bootstrap_resamples;
        let intervals =
            format!("95 % intervals (block bootstrap over the fit windows, {n} resamples)");
        let ranges =
            match (n, a.per_bag) {
                (0, false) => String::new(),
                (_, false) => format!("\n# uncertainty: {intervals}."),
                (_, true) => format!(
                "\n# effects: those some bag selected alone and some bag needs beside the others; \
                 values: them fitted\n# to all the bags.\n# uncertainty: ranges spanning those values and each bag \
                 fitted alone with them{}.",
                if n == 0 { String::new() } else { format!(",\n# with their {intervals}") }
            ),
            };
        let text = format!(
            "# Twin parameters calibrated by `phantom sysid` from {} bag(s); read by the twin, the\n# simulator and training (phantom_core::twin::TwinParams).{ranges}\n{body}",
            a.bags.len()
        );
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(dir) = &a.per_window {
        let spans = r.windowed.as_ref().map_or(&[][..], |w| &w.spans[..]);
        anyhow::ensure!(
            !spans.is_empty(),
            "--per-window: the recording is too short for {} spans of >= {} fit windows each",
            settings.drift_windows,
            phantom_core::sysid::drift::MIN_SPAN_WINDOWS
        );
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, sp) in spans.iter().enumerate() {
            let body = serde_norway::to_string(&ParamsFile {
                twin: RosParams {
                    ros_parameters: &sp.twin,
                },
            })?;
            let p = dir.join(format!("twin_window_{i}.yaml"));
            let text = format!(
                "# Twin parameters calibrated by `phantom sysid` on {:.0}-{:.0} s of the recording alone ({} fit windows).\n{body}",
                sp.t_s[0], sp.t_s[1], sp.windows
            );
            std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        }
    }
    Ok(())
}

/// Runs `phantom sysid`.
pub fn run(a: SysidArgs) -> Result<()> {
    let initial = match &a.params {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            TwinParams::from_params_file(&text)
                .with_context(|| format!("twin params {}", p.display()))?
        }
        None => TwinParams {
            effects: vec![],
            ..TwinParams::default()
        },
    };
    let recs = a
        .bags
        .iter()
        .map(|b| read_bag(b, &a))
        .collect::<Result<Vec<_>>>()?;
    let settings = SysidSettings {
        bootstrap_resamples: a.bootstrap,
        ..SysidSettings::default()
    };
    // The core names the setting; on this command line it is a flag.
    let hint = |e: SysidError| match e {
        SysidError::TooFewBlocks { .. } => anyhow::anyhow!("{e} [`--bootstrap 0` here]"),
        e => e.into(),
    };
    let (mut out, fits): (Outcome, Vec<RecordingFit>) = if a.per_bag {
        let each = identify_per_recording(&recs, &initial, &settings)
            .map_err(hint)
            .with_context(|| {
                let bags: Vec<String> = (a.bags.iter().enumerate())
                    .map(|(i, b)| format!("recording {i} = {}", b.display()))
                    .collect();
                format!(
                    "identifying each bag alone (--per-bag; {})",
                    bags.join(", ")
                )
            })?;
        (each.outcome, each.recordings)
    } else {
        (identify(&recs, &initial, &settings).map_err(hint)?, vec![])
    };
    out.report.per_bag = fits
        .iter()
        .map(|f| f.report(a.bags.get(f.recording).map(|b| b.display().to_string())))
        .collect();
    print_report(&a, &out, &fits, &settings);
    let r = &out.report;
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(r)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    write_twins(&a, &out, &settings)?;
    if let Some(p) = &a.plot {
        match plot(p, &out) {
            Ok(()) => {}
            Err(e) => eprintln!("phantom sysid: plot skipped: {e}"),
        }
    }
    Ok(())
}

const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

fn ensure_font() -> Result<()> {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT.get_or_init(|| {
        FONTS.iter().any(|p| {
            std::fs::read(p).is_ok_and(|bytes| {
                // plotters keeps the font for the process's life: leaking one file is that.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font(
                    "sans-serif",
                    plotters::style::FontStyle::Normal,
                    bytes,
                )
                .is_ok()
            })
        })
    });
    anyhow::ensure!(
        ok,
        "no TrueType font found (looked for {})",
        FONTS.join(", ")
    );
    Ok(())
}

/// The validation window with the longest measured path, simulated open loop with the given and
/// the calibrated twin, in the frame of its start.
fn plot(path: &Path, out: &Outcome) -> Result<()> {
    ensure_font()?;
    let ds = &out.dataset;
    let path_len = |w: &Window| -> f64 {
        (w.start..w.start + w.len)
            .map(|k| {
                (ds.meas[k + 1].x_m - ds.meas[k].x_m).hypot(ds.meas[k + 1].y_m - ds.meas[k].y_m)
            })
            .sum()
    };
    let win = out
        .windows
        .validation
        .iter()
        .copied()
        .max_by(|a, b| path_len(a).total_cmp(&path_len(b)))
        .context("no validation window")?;
    let m0 = ds.meas[win.start];
    let (s0, c0) = m0.theta_rad.sin_cos();
    let local = |x: f64, y: f64| {
        let (dx, dy) = (x - m0.x_m, y - m0.y_m);
        (c0 * dx + s0 * dy, -s0 * dx + c0 * dy)
    };
    let meas: Vec<(f64, f64)> = (win.start..=win.start + win.len)
        .map(|k| local(ds.meas[k].x_m, ds.meas[k].y_m))
        .collect();
    let pred = |p: &TwinParams| -> Vec<(f64, f64)> {
        simulate(ds, &effects_of(p), win, out.windows.warmup)
            .iter()
            .map(|s| local(s.state.x_m, s.state.y_m))
            .collect()
    };
    let series = [
        ("measured", meas, BLACK),
        ("twin before", pred(&out.initial), RED),
        ("twin after sysid", pred(&out.params), BLUE),
    ];
    let all = || series.iter().flat_map(|s| s.1.iter().copied());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in all() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let span = (x1 - x0).max(y1 - y0).max(0.1) * 0.55;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "validation segment {:.0} s: predicted vs measured (pose err at 2 s {:.3} -> {:.3} m)",
                    win.len as f64 * ds.sample_dt_s,
                    out.report.error_before.pose_err,
                    out.report.error_after.pose_err
                ),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(cx - span..cx + span, cy - span..cy + span)?;
        chart
            .configure_mesh()
            .x_desc("x, m (start frame)")
            .y_desc("y, m")
            .draw()?;
        for (name, pts, color) in &series {
            let c = *color;
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
}
