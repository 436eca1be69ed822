//! The real labelled scans of the fixture (`tests/data/perception/`, eight TerraSentia scans of
//! `nn_lidar_perception`, MIT): converted, checked against their hand labels, projected as the
//! node projects a cloud, and measured (`perception-eval` on a tiny budget).
use std::path::{Path, PathBuf};

use phantom_msgs::livox_cloud::livox_cloud;
use phantom_msgs::{Header, Imu, Quaternion, Time};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::{read_contract, Policy, Task};
use phantom_train::perception::measure::{measure, NodeModel};
use phantom_train::perception::plots::{convert, read_labels, PlotGeometry, SplitSettings};
use phantom_train::perception::project::node_grid_settings;
use phantom_train::perception::{LabelledScan, Split};
use phantom_train::tasks::training_grid;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/perception/nn_lidar_perception")
}

fn bundled() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/under_canopy")
}

fn scans() -> Vec<LabelledScan> {
    let labels = read_labels(&fixture().join("tags/Label_Data1.csv")).expect("labels");
    assert_eq!(labels.len(), 8);
    let (scans, report) = convert(
        &fixture().join("train1"),
        &labels,
        "train1",
        &PlotGeometry::default(),
        &SplitSettings::default(),
    )
    .expect("converts");
    assert_eq!(report.scans, 8);
    assert!(report.bad_labels.is_empty() && report.missing_plots.is_empty());
    scans
}

/// Signed distance from `p` to the line through `a` and `b`, m.
fn distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f64 {
    let (ax, ay, bx, by) = (
        f64::from(a[0]),
        f64::from(a[1]),
        f64::from(b[0]),
        f64::from(b[1]),
    );
    let (dx, dy) = (bx - ax, by - ay);
    ((f64::from(p[0]) - ax) * dy - (f64::from(p[1]) - ay) * dx) / dx.hypot(dy)
}

#[test]
fn the_plots_become_points_on_their_hand_labelled_rows() {
    let scans = scans();
    let ids: Vec<&str> = scans.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "train1/image1",
            "train1/image852",
            "train1/image857",
            "train1/image10163",
            "train1/image16409",
            "train1/image16491",
            "train1/image16993",
            "train1/image17351"
        ]
    );
    let validation: Vec<&str> = scans
        .iter()
        .filter(|s| s.split == Split::Validation)
        .map(|s| s.id.as_str())
        .collect();
    assert_eq!(
        validation,
        [
            "train1/image16409",
            "train1/image16491",
            "train1/image16993"
        ]
    );
    for s in &scans {
        let g = s.geometry().expect("a corridor");
        // The labels: rows 0.4–0.95 m apart at the robot (two hand-clicked lines are seldom
        // parallel), the robot between them.
        assert!((0.4..0.95).contains(&g.spacing_m), "{}: {g:?}", s.id);
        assert!(g.offset_m.abs() < 0.5 * g.spacing_m, "{}: {g:?}", s.id);
        assert!(
            (500..1200).contains(&s.points_xy_m.len()),
            "{}: {} points",
            s.id,
            s.points_xy_m.len()
        );
        // Independent of the conversion: a person clicked the rows on the plot (on the edge
        // of a row's band of stems and leaves, often). Between each labelled segment's ends,
        // the converted points crowd on its line: more than twice as many within 8 cm of it
        // as within 8 cm of the corridor's centre line, which is free (a wrong scale, offset
        // or flip of the frames puts the points elsewhere).
        for (row, other) in [(s.left_row, s.right_row), (s.right_row, s.left_row)] {
            let (x0, x1) = (row.a_m[0].min(row.b_m[0]), row.a_m[0].max(row.b_m[0]));
            let d: Vec<f64> = s
                .points_xy_m
                .iter()
                .filter(|p| p[0] >= x0 && p[0] <= x1)
                .map(|p| distance(*p, row.a_m, row.b_m))
                .collect();
            let band = |c: f64| d.iter().filter(|v| (*v - c).abs() < 0.08).count();
            let inward = 0.5 * g.spacing_m * distance(other.a_m, row.a_m, row.b_m).signum();
            let (on, corridor) = (band(0.0), band(inward));
            assert!(
                on >= 10 && on > 2 * corridor,
                "{}: {on} points on {row:?}, {corridor} in the corridor beside it",
                s.id
            );
        }
    }
}

#[test]
fn the_measure_runs_the_node_grid_and_command_path() {
    let scans = scans();
    let contract = read_contract(&bundled().join("encoder.onnx")).expect("contract");
    // The grid the node builds for the bundled model is the one it was trained on.
    assert_eq!(node_grid_settings(&contract), training_grid());

    // The node's own pipeline, fed each scan as the Livox cloud the measure builds, commands
    // the ω the measure reports, bit for bit.
    let settings = GridPolicySettings {
        grid: training_grid(),
        ..GridPolicySettings::default()
    };
    let mut model = NodeModel::load(&bundled()).expect("bundled model");
    let imu = Imu {
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
        ..Imu::default()
    };
    for (k, scan) in scans.iter().enumerate() {
        let policy = Policy::load(
            &bundled().join("encoder.onnx"),
            &bundled().join("decoder.onnx"),
            &settings.policy_config(Task::UNDER_CANOPY).expect("config"),
        )
        .expect("load");
        let mut node =
            GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, policy).expect("pipeline");
        let t_ns = 1_700_000_000_000_000_000 + k as u64;
        let header = Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "livox_frame".into(),
        };
        let mut imu = imu.clone();
        imu.header = header.clone();
        node.on_imu(&imu, t_ns).expect("imu");
        let cloud = livox_cloud(header, model.projector.cloud_points(scan));
        node.on_cloud(&cloud, t_ns).expect("cloud");
        let (cycle, err) = node.tick(t_ns);
        assert!(err.is_none(), "{err:?}");
        let want = cycle.policy.expect("the policy ran").omega_rad_s;
        let got = model.omega(scan).expect("measure");
        assert_eq!(got.to_bits(), f64::from(want).to_bits(), "{}", scan.id);
    }

    let report = measure(&scans, &bundled(), "fixture").expect("measure");
    println!("{}", report.table());
    assert_eq!(report.scans, 8);
    let [model_r, centroid, line] = &report.methods[..] else {
        panic!("three methods: {:?}", report.methods);
    };
    for m in [model_r, centroid, line] {
        assert_eq!(m.overall.n, 8);
        assert_eq!(m.by_heading.iter().map(|a| a.n).sum::<usize>(), 8);
        assert!(m.correlation.is_finite(), "{m:?}");
    }
    // The centroid of mirrored cells is the mirrored centroid (up to points on cell edges).
    assert!(centroid.mirror_error[1] < 0.01, "{centroid:?}");
    // The line fit finds the labelled rows on the grid.
    let [h50, _] = line.heading_error_rad.expect("line fit estimates the rows");
    let [o50, _] = line.offset_error_m.expect("offsets");
    assert!(
        h50 < 0.15 && o50 < 0.1,
        "line fit: heading {h50} rad, offset {o50} m"
    );
    assert!(line.overall.agree >= 5, "{line:?}");
}

/// The three commands on the fixture, each with a tiny budget: plots → scans file → the
/// measure → the CNN trained and reported on the fixture's validation scans.
#[test]
fn the_perception_commands_run_on_the_fixture() {
    use phantom_train::perception::measure::{run as eval, PerceptionEvalArgs};
    use phantom_train::perception::scans_cmd::{run as scans_cmd, PerceptionScansArgs};
    use phantom_train::perception::train_cmd::{run as train, PerceptionArgs};
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("train1.jsonl");
    let report = scans_cmd(&PerceptionScansArgs {
        plots: fixture().join("train1"),
        labels: fixture().join("tags/Label_Data1.csv"),
        out: file.clone(),
        name: None,
        block_len: 200,
        validation_share: 0.2,
        split_seed: 26,
    })
    .expect("perception-scans");
    assert_eq!((report.scans, report.validation), (8, 3));
    assert_eq!(
        phantom_train::perception::scan::read_jsonl(&file).expect("read back"),
        scans()
    );
    let r = eval(&PerceptionEvalArgs {
        scans: file.clone(),
        model: bundled(),
        split: Some(Split::Validation),
        limit: 2,
        json: true,
    })
    .expect("perception-eval");
    assert_eq!(r.scans, 2);
    let out = dir.path().join("cnn");
    let r = train(&PerceptionArgs {
        scans: file,
        out: out.clone(),
        synthetic: 8,
        epochs: 2,
        batch: 4,
        lr: 1e-3,
        max_grad_norm: 5.0,
        seed: 3,
        limit_real: 0,
    })
    .expect("perception");
    assert_eq!((r.real_train, r.synthetic, r.validation), (5, 8, 3));
    assert_eq!(r.epoch_loss.len(), 2);
    assert!(r.epoch_loss.iter().all(|l| l.is_finite()));
    assert_eq!(r.methods[0].overall.n, 3);
    for f in [
        "row_geometry.onnx",
        "row_cnn.json",
        "perception_report.json",
    ] {
        assert!(out.join(f).is_file(), "{f} not written");
    }
    // The saved network is a consistent one.
    let net: phantom_train::perception::cnn::RowCnn =
        serde_json::from_str(&std::fs::read_to_string(out.join("row_cnn.json")).expect("read"))
            .expect("a RowCnn");
    net.trunk.validate().expect("consistent");
}
