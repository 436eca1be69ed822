//! `phantom demo --task field`: the whole field in the twin through the field node's pipeline
//! (`FieldPipeline`): N rows joined by row changes, no placing; recorded to a bag as the robot's
//! recorder would (clouds, IMU, odometry, `/cmd_vel`, `/phantom/status`, `/phantom/resume`),
//! replayed bit for bit by `phantom replay --node field`, and drawn over the field's stems
//! with row ends, turns and interventions marked (`field.png` in the report).
//!
//! With `--fields K` it is the benchmark: K randomized fields (seeds `--seed`…, row length
//! `--row-length-m`, spacing 0.70–0.82 m, curvature ±0.02 /m, gaps, clutter in the corridors,
//! first turn alternating left/right by field), no bags, and the figures: metres per
//! intervention, stem contacts per 100 m, row-change success by direction, OOD rates.
use std::path::Path;

use crate::sim::field_drive::{
    drive_field, random_field, DriveLimits, FieldRun, FieldWorld, Sample,
};
use anyhow::{anyhow, Context as _, Result};
use phantom::field_node::{configure_field, event_text, pipeline_of, FieldConfigured};
use phantom::install_layout;
use phantom::ros_args::RosArgs;
use phantom_bag::{BagWriter, QosProfile, WriterSettings};
use phantom_core::expert::TurnDirection;
use phantom_core::field_mission::MissionEvent;
use phantom_core::world::{FieldSettings, LidarEmulator, LidarSettings};
use phantom_msgs::{Imu, Odometry, PointCloud2, StringMsg, Twist};
use phantom_pipelines::status::CycleStatus;
use plotters::prelude::*;

use crate::demo_cmd::{DemoArgs, DemoLidar, Side};
use crate::node_choice::NodeChoice;
use crate::replay_cmd::ReplayArgs;

const T0_NS: u64 = 1_700_000_000_000_000_000;

fn configured(a: &DemoArgs) -> Result<(FieldConfigured, Option<std::path::PathBuf>)> {
    let params = match &a.params {
        Some(name) => Some(
            install_layout::resolve(name, "params")
                .ok_or_else(|| anyhow!("params file {name} not found"))?,
        ),
        None => None,
    };
    if a.model.is_some() {
        return Err(anyhow!(
            "--model: the field node has two models; set under_canopy_model_dir and \
             row_change_model_dir in --params"
        ));
    }
    let args = RosArgs {
        params_files: params.iter().cloned().collect(),
        ..RosArgs::default()
    };
    Ok((configure_field("field", &args)?, params))
}

fn side(s: Side) -> TurnDirection {
    match s {
        Side::Left => TurnDirection::Left,
        Side::Right => TurnDirection::Right,
    }
}

/// Runs `phantom demo --task field`.
pub fn run(a: &DemoArgs) -> Result<()> {
    // The field drive scans with the training's planes (`drive_field`); refuse rather than
    // silently drive another LiDAR than the one asked for.
    if a.lidar == DemoLidar::Mid360 {
        return Err(anyhow!(
            "--lidar mid360: the field drive emulates the training's LiDAR planes only; use \
             --task under-canopy or row-change for full Mid-360 clouds"
        ));
    }
    if let Some(k) = a.fields {
        return bench(a, k);
    }
    let (mut c, params_file) = configured(a)?;
    let rows = a.rows.unwrap_or(3).max(1);
    let first_turn = side(a.first_turn);
    let settings = if a.randomize {
        random_field(a.seed, a.row_length_m, a.max_curvature_per_m)
    } else {
        FieldSettings::default()
    };
    let w = FieldWorld::generate(settings, rows, first_turn, a.seed)?;
    // The operator measures the spacing and tells the node; the mission drives `rows`.
    c.params.row_change.row_spacing_m = w.field.settings().row_spacing_m;
    c.turn.settings.row_change.row_spacing_m = w.field.settings().row_spacing_m;
    c.params.field.rows = rows;
    c.params.field.first_turn = first_turn;
    // The replay re-runs the node from a params file: write the one this run used.
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let used = a.out_dir.join("field_params.yaml");
    write_params(&used, &c, params_file.as_deref())?;
    let mut pipeline = pipeline_of(&c)?;
    let mut twin = crate::demo_cmd::load_twin()?;
    let lidar = LidarEmulator::new(LidarSettings::default()).map_err(|e| anyhow!("lidar: {e}"))?;

    let bag = a.out_dir.join("demo.mcap");
    let mut w_bag = BagWriter::create(&bag, WriterSettings::default())?;
    w_bag.add_topic::<PointCloud2>("/livox/lidar", &[QosProfile::sensor_data()])?;
    w_bag.add_topic::<Imu>("/bno055/imu", &[QosProfile::sensor_data()])?;
    w_bag.add_topic::<Odometry>("/dlio/odom_node/odom", &[QosProfile::sensor_data()])?;
    w_bag.add_topic::<Twist>("/cmd_vel", &[QosProfile::reliable()])?;
    w_bag.add_topic::<StringMsg>("/phantom/status", &[QosProfile::reliable()])?;
    w_bag.add_topic::<StringMsg>("/phantom/resume", &[QosProfile::reliable()])?;
    let mut sink = |s: Sample<'_>| -> Result<()> {
        match s {
            Sample::Imu(m, t) => w_bag.write("/bno055/imu", m, t, t)?,
            Sample::Odom(m, t) => w_bag.write("/dlio/odom_node/odom", m, t, t)?,
            Sample::Cloud(m, t) => w_bag.write("/livox/lidar", m, t, t)?,
            Sample::Tick(fc, t) => {
                let c = fc.cycle.cmd;
                w_bag.write("/cmd_vel", &Twist::planar(c.v_m_s, c.omega_rad_s), t, t)?;
                let status = CycleStatus::of_field(fc, t, None);
                w_bag.write(
                    "/phantom/status",
                    &StringMsg {
                        data: status.to_json(),
                    },
                    t,
                    t,
                )?;
                for e in &fc.events {
                    println!("t {:6.1} s: {}", (t - T0_NS) as f64 * 1e-9, event_text(e));
                }
            }
            Sample::Resume(note, t) => {
                println!(
                    "t {:6.1} s: a person resumes: {note}",
                    (t - T0_NS) as f64 * 1e-9
                );
                w_bag.write(
                    "/phantom/resume",
                    &StringMsg {
                        data: note.to_owned(),
                    },
                    t,
                    t,
                )?
            }
        }
        Ok(())
    };
    let limits = DriveLimits {
        max_s: a.max_row_s * f64::from(rows) * 2.0,
        max_interventions: 5,
        t0_ns: T0_NS,
        seed: a.seed.wrapping_add(1),
    };
    let run = drive_field(&mut pipeline, &mut twin, &w, &lidar, &limits, &mut sink)?;
    w_bag.finish()?;
    print_run(&run, rows);
    println!("recorded {}", bag.display());

    let report = a.out_dir.join("report");
    crate::replay_cmd::run(ReplayArgs::for_demo(
        bag,
        Some(used),
        None,
        a.out_dir.join("replay.mcap"),
        report.clone(),
        NodeChoice::Field,
    ))?;
    draw_field(&report.join("field.png"), &w, &run)?;
    add_to_html(&report.join("report.html"), "field.png")?;
    println!(
        "look at: {} (open it in a browser; field.png: the drive over the stems), {} and {} \
         (open them in Foxglove)",
        report.join("report.html").display(),
        a.out_dir.join("demo.mcap").display(),
        a.out_dir.join("replay.mcap").display()
    );
    Ok(())
}

/// Writes the params the run used (the package's, the user's file, the field's spacing and
/// the mission's rows) as one params file for the replay.
fn write_params(path: &Path, c: &FieldConfigured, _user: Option<&Path>) -> Result<()> {
    let mut p = c.params.clone();
    // The models as found (absolute), so the replay loads the same files.
    p.under_canopy_model_dir = c.row.model_dir.display().to_string();
    p.row_change_model_dir = c.turn.model_dir.display().to_string();
    let body = serde_norway::to_string(&p).context("serializing the field params")?;
    let mut text = String::from("field:\n  ros__parameters:\n");
    for line in body.lines() {
        text.push_str("    ");
        text.push_str(line);
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn print_run(run: &FieldRun, rows: u32) {
    let ok = |d: TurnDirection| {
        let of: Vec<_> = run.turns.iter().filter(|t| t.direction == d).collect();
        format!("{}/{}", of.iter().filter(|t| t.success).count(), of.len())
    };
    println!(
        "field: {} of {rows} rows finished{}, {:.1} m in {:.0} s, {} interventions, {} \
         recoveries, {} stem contacts, {} clutter contacts; row changes left {}, right {}; \
         OOD row {}/{}, row change {}/{}",
        run.rows_finished,
        if run.done { " (done)" } else { "" },
        run.distance_m,
        run.duration_s,
        run.interventions.len(),
        run.recoveries,
        run.stem_hits,
        run.obstacle_hits,
        ok(TurnDirection::Left),
        ok(TurnDirection::Right),
        run.ood.row_ood,
        run.ood.row_commands,
        run.ood.turn_ood,
        run.ood.turn_commands,
    );
}

/// The drive over the field's stems: the trajectory, row ends (triangles), row changes' starts
/// (blue) and entries (green), recoveries (orange) and interventions (red crosses).
fn draw_field(path: &Path, w: &FieldWorld, run: &FieldRun) -> Result<()> {
    crate::replay::plots::ensure_font()?;
    let stems: Vec<(f64, f64)> = w.field.stems().iter().map(|c| (c.x_m, c.y_m)).collect();
    let clutter: Vec<(f64, f64)> = w.field.obstacles().iter().map(|c| (c.x_m, c.y_m)).collect();
    let all = stems
        .iter()
        .chain(
            run.trajectory
                .iter()
                .map(|p| (p[0], p[1]))
                .collect::<Vec<_>>()
                .iter(),
        )
        .copied()
        .collect::<Vec<_>>();
    let (x0, x1) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.0), a.1.max(p.0))
    });
    let (y0, y1) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.1), a.1.max(p.1))
    });
    let (x0, x1, y0, y1) = (x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0);
    let width = 1400u32;
    let height = ((f64::from(width) * (y1 - y0) / (x1 - x0)).clamp(300.0, 1400.0)) as u32 + 80;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    let e = |x: String| anyhow!("drawing {}: {x}", path.display());
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "field drive over the stems: ▲ row end, ● turn start (blue) / row entered (green) / recovery (orange), red ✕ intervention, black ✕ stem contact",
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let green = RGBColor(40, 140, 40);
    chart
        .draw_series(stems.iter().map(|&p| Circle::new(p, 1, green.filled())))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(clutter.iter().map(|&p| Circle::new(p, 3, BLACK.filled())))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(LineSeries::new(
            run.trajectory.iter().map(|p| (p[0], p[1])),
            &BLUE,
        ))
        .map_err(|x| e(x.to_string()))?;
    let orange = RGBColor(240, 140, 0);
    let marks = |want: fn(&MissionEvent) -> Option<[f64; 2]>| -> Vec<(f64, f64)> {
        run.events
            .iter()
            .filter_map(|(_, ev)| want(ev))
            .map(|p| (p[0], p[1]))
            .collect()
    };
    let turns = marks(|ev| match ev {
        MissionEvent::RowChangeStarted { at, .. } => Some(*at),
        _ => None,
    });
    let entries = marks(|ev| match ev {
        MissionEvent::RowEntered { at, .. } => Some(*at),
        _ => None,
    });
    let recoveries = marks(|ev| match ev {
        MissionEvent::Recovering { at, .. } => Some(*at),
        _ => None,
    });
    let ends = marks(|ev| match ev {
        MissionEvent::RowEnd { at, .. } | MissionEvent::Done { at } => Some(*at),
        _ => None,
    });
    let interventions = marks(|ev| match ev {
        MissionEvent::Intervention(i) => Some([i.x_m, i.y_m]),
        _ => None,
    });
    for (pts, colour, size) in [
        (turns, BLUE, 6),
        (entries, green, 6),
        (recoveries, orange, 7),
    ] {
        chart
            .draw_series(
                pts.into_iter()
                    .map(|p| Circle::new(p, size, colour.filled())),
            )
            .map_err(|x| e(x.to_string()))?;
    }
    chart
        .draw_series(
            ends.into_iter()
                .map(|p| TriangleMarker::new(p, 5, MAGENTA.filled())),
        )
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(
            interventions
                .into_iter()
                .map(|p| Cross::new(p, 8, RED.stroke_width(3))),
        )
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

/// Adds `image` to the report page, first.
fn add_to_html(path: &Path, image: &str) -> Result<()> {
    let html =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let tag = format!("<h2>field</h2><img src=\"{image}\" style=\"max-width:100%\">");
    let html = match html.find("<img") {
        Some(at) => format!("{}{tag}{}", &html[..at], &html[at..]),
        None => html.replace("</body>", &format!("{tag}</body>")),
    };
    std::fs::write(path, html).with_context(|| format!("writing {}", path.display()))
}

/// The benchmark's figures over all fields.
#[derive(Debug, Default, serde::Serialize)]
struct Bench {
    fields: u32,
    rows_per_field: u32,
    row_length_m: f64,
    max_curvature_per_m: f64,
    distance_m: f64,
    interventions: usize,
    metres_per_intervention: Option<f64>,
    stem_contacts: u32,
    stem_contacts_per_100_m: f64,
    clutter_contacts: u32,
    recoveries: u32,
    fields_done: u32,
    row_change_left: [usize; 2],
    row_change_right: [usize; 2],
    row_change_success_left: Option<f64>,
    row_change_success_right: Option<f64>,
    ood_rate_under_canopy: Option<f64>,
    ood_rate_row_change: Option<f64>,
    intervention_reasons: std::collections::BTreeMap<String, usize>,
}

fn bench(a: &DemoArgs, k: u32) -> Result<()> {
    let (c0, _) = configured(a)?;
    let rows = a.rows.unwrap_or(4).max(1);
    let lidar = LidarEmulator::new(LidarSettings::default()).map_err(|e| anyhow!("lidar: {e}"))?;
    let mut b = Bench {
        fields: k,
        rows_per_field: rows,
        row_length_m: a.row_length_m,
        ..Bench::default()
    };
    let (mut row_ood, mut row_n, mut turn_ood, mut turn_n) = (0u64, 0u64, 0u64, 0u64);
    for i in 0..k {
        let seed = a.seed + u64::from(i);
        let first_turn = if i % 2 == 0 {
            TurnDirection::Left
        } else {
            TurnDirection::Right
        };
        let w = FieldWorld::generate(
            random_field(seed, a.row_length_m, a.max_curvature_per_m),
            rows,
            first_turn,
            seed,
        )?;
        let mut c = c0.clone();
        c.params.row_change.row_spacing_m = w.field.settings().row_spacing_m;
        c.turn.settings.row_change.row_spacing_m = w.field.settings().row_spacing_m;
        c.params.field.rows = rows;
        c.params.field.first_turn = first_turn;
        let mut pipeline = pipeline_of(&c)?;
        let mut twin = crate::demo_cmd::load_twin()?;
        let limits = DriveLimits {
            max_s: (a.row_length_m / 0.3 + 60.0) * f64::from(rows),
            max_interventions: 20,
            t0_ns: T0_NS,
            seed: seed.wrapping_add(1),
        };
        let run = drive_field(&mut pipeline, &mut twin, &w, &lidar, &limits, &mut |_| {
            Ok(())
        })?;
        if !a.json && !a.markdown {
            for (t, e) in &run.events {
                eprintln!("  t {:6.1} s: {}", (t - T0_NS) as f64 * 1e-9, event_text(e));
            }
            std::fs::create_dir_all(&a.out_dir)
                .with_context(|| format!("creating {}", a.out_dir.display()))?;
            draw_field(&a.out_dir.join(format!("field_{i}.png")), &w, &run)?;
            eprint!(
                "field {i} (seed {seed}, spacing {:.3} m): ",
                w.field.settings().row_spacing_m
            );
            print_run(&run, rows);
        }
        b.distance_m += run.distance_m;
        b.interventions += run.interventions.len();
        for i in &run.interventions {
            *b.intervention_reasons.entry(i.reason.clone()).or_default() += 1;
        }
        b.stem_contacts += run.stem_hits;
        b.clutter_contacts += run.obstacle_hits;
        b.recoveries += run.recoveries;
        b.fields_done += u32::from(run.done);
        for t in &run.turns {
            let slot = match t.direction {
                TurnDirection::Left => &mut b.row_change_left,
                TurnDirection::Right => &mut b.row_change_right,
            };
            slot[0] += usize::from(t.success);
            slot[1] += 1;
        }
        row_ood += run.ood.row_ood;
        row_n += run.ood.row_commands;
        turn_ood += run.ood.turn_ood;
        turn_n += run.ood.turn_commands;
    }
    b.max_curvature_per_m = a.max_curvature_per_m;
    b.metres_per_intervention =
        (b.interventions > 0).then(|| b.distance_m / b.interventions as f64);
    b.stem_contacts_per_100_m = f64::from(b.stem_contacts) * 100.0 / b.distance_m.max(1e-9);
    let rate = |s: [usize; 2]| (s[1] > 0).then(|| s[0] as f64 / s[1] as f64);
    b.row_change_success_left = rate(b.row_change_left);
    b.row_change_success_right = rate(b.row_change_right);
    b.ood_rate_under_canopy = (row_n > 0).then(|| row_ood as f64 / row_n as f64);
    b.ood_rate_row_change = (turn_n > 0).then(|| turn_ood as f64 / turn_n as f64);
    if a.markdown {
        println!("{}", markdown(&b));
    } else {
        println!("{}", serde_json::to_string(&b)?);
    }
    Ok(())
}

/// The benchmark's figures as the README's table: a header and one row.
fn markdown(b: &Bench) -> String {
    let reasons = if b.intervention_reasons.is_empty() {
        String::new()
    } else {
        let each: Vec<String> = (b.intervention_reasons.iter())
            .map(|(why, n)| match n {
                1 => why.clone(),
                _ => format!("{why} ×{n}"),
            })
            .collect();
        format!(" ({})", each.join("; "))
    };
    let rate = |r: Option<f64>| r.map_or("—".to_string(), |r| format!("{r:.2}"));
    format!(
        "| distance | interventions | m per intervention | stem contacts per 100 m | row \
         changes left / right | OOD under-canopy / row change |\n\
         |---|---|---|---|---|---|\n\
         | {} m | {}{reasons} | {} | {:.2} ({}) | {}/{}, {}/{} | {}, {} |",
        thousands(b.distance_m),
        b.interventions,
        b.metres_per_intervention.map_or("—".to_string(), thousands),
        b.stem_contacts_per_100_m,
        b.stem_contacts,
        b.row_change_left[0],
        b.row_change_left[1],
        b.row_change_right[0],
        b.row_change_right[1],
        rate(b.ood_rate_under_canopy),
        rate(b.ood_rate_row_change),
    )
}

/// `x` rounded to a whole number, its thousands separated by commas (2,164).
fn thousands(x: f64) -> String {
    let digits = format!("{:.0}", x.abs());
    let mut out = String::new();
    for (k, c) in digits.chars().enumerate() {
        if k > 0 && (digits.len() - k) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if x < -0.5 {
        out.insert(0, '-');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::thousands;

    #[test]
    fn thousands_are_separated_by_commas() {
        assert_eq!(thousands(2164.4), "2,164");
        assert_eq!(thousands(92.2), "92");
        assert_eq!(thousands(1_234_567.0), "1,234,567");
    }
}
