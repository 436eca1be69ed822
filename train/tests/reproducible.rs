//! Tiny-budget smoke runs: Stage II PPO and `phantom eval` with the same seed give the same
//! metrics and the same model bytes (CleanRL-style budget test).
mod common;

use clap::Parser;
use phantom_train::controller::Variant;
use phantom_train::eval::{self, EvalArgs};
use phantom_train::ppo::{self, Stage2Args};

fn stage2_once(
    root: &std::path::Path,
    name: &str,
    variant: Variant,
    task: &str,
) -> (String, Vec<u8>, String) {
    stage2_on(root, name, variant, task, "native", "sparse", &[])
}

fn stage2_on(
    root: &std::path::Path,
    name: &str,
    variant: Variant,
    task: &str,
    backend: &str,
    first_layer: &str,
    extra: &[&str],
) -> (String, Vec<u8>, String) {
    let ctrl_dir = root.join(format!("ctrl-{name}"));
    common::write_controller(&ctrl_dir, variant);
    let out = root.join(name);
    let mut argv = vec![
        "stage2",
        "--task",
        task,
        "--controller",
        ctrl_dir.to_str().unwrap_or_default(),
        "--out",
        out.to_str().unwrap_or_default(),
        "--total-timesteps",
        "256",
        "--num-envs",
        "4",
        "--num-steps",
        "32",
        "--update-epochs",
        "2",
        "--seed",
        "3",
        // The row change's curriculum and early stopping, so their draws are pinned too.
        "--spawn-curriculum",
        "0.5",
        "--curriculum-window",
        "0.3",
        "--target-kl",
        "0.01",
        "--backend",
        backend,
        "--first-layer",
        first_layer,
    ];
    if task == "row-change" {
        argv.push("--asymmetric-critic");
    }
    argv.extend(extra);
    let args = Stage2Args::parse_from(argv);
    let r = ppo::run(&args).expect("stage2");
    let e = eval::run(&EvalArgs::parse_from([
        "eval",
        "--task",
        task,
        "--model",
        out.to_str().unwrap_or_default(),
        "--episodes",
        "4",
        "--num-envs",
        "2",
        "--json",
    ]))
    .expect("eval");
    let enc = std::fs::read(out.join("encoder.onnx")).expect("encoder");
    let metrics = std::fs::read_to_string(out.join("metrics.jsonl")).expect("metrics");
    (
        format!("{} {} {:?}", r.train_success_rate, r.episodes, e),
        enc,
        metrics,
    )
}

#[test]
fn same_seed_same_metrics_and_model() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The row change draws its spawns along the maneuver from the same streams.
    for (v, task) in [
        (Variant::Lpc, "waypoint"),
        (Variant::VqLpc, "waypoint"),
        (Variant::Lpc, "row-change"),
    ] {
        let a = stage2_once(dir.path(), &format!("{v:?}-{task}-a"), v, task);
        let b = stage2_once(dir.path(), &format!("{v:?}-{task}-b"), v, task);
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1, "{v:?} {task}: encoder bytes differ");
        assert_eq!(a.2, b.2);
    }
}

/// Candle's matrix products are multithreaded; a seed still gives the same run, on the grid
/// task's wide actor too, and a different one from the native backend's (rounding differs).
/// The backend computes the dense passes (`--first-layer dense`; the sparse ones are always
/// the hand-written loops), and the sparse passes differ from both by rounding only.
#[test]
fn candle_backend_same_seed_same_metrics_and_model() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (v, task) in [(Variant::VqLpc, "waypoint"), (Variant::Lpc, "under-canopy")] {
        let run = |name: &str, backend, first| {
            stage2_on(
                dir.path(),
                &format!("{v:?}-{task}-{name}"),
                v,
                task,
                backend,
                first,
                &[],
            )
        };
        let a = run("ca", "candle", "dense");
        let b = run("cb", "candle", "dense");
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1, "{v:?} {task}: encoder bytes differ");
        assert_eq!(a.2, b.2);
        let n = run("n", "native", "dense");
        assert_ne!(a.2, n.2, "{v:?} {task}: candle's run is the native one");
        let s = run("s", "candle", "sparse");
        assert_eq!(
            s.2,
            run("sn", "native", "sparse").2,
            "sparse passes ignore the backend"
        );
        assert_ne!(s.2, n.2, "{v:?} {task}: the sparse run is the dense one");
    }
}

/// The actor's and the critic's passes on one thread or side by side on two: the same run, to
/// the byte, on a Gaussian grid task and on a categorical one with the asymmetric critic.
#[test]
fn net_threads_do_not_change_the_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (v, task) in [
        (Variant::Lpc, "under-canopy"),
        (Variant::VqLpc, "row-change"),
    ] {
        let run = |threads: &str| {
            stage2_on(
                dir.path(),
                &format!("{v:?}-{task}-t{threads}"),
                v,
                task,
                "native",
                "sparse",
                &["--net-threads", threads],
            )
        };
        let (one, two) = (run("1"), run("2"));
        assert_eq!(one.0, two.0, "{v:?} {task}: reports differ");
        assert_eq!(one.1, two.1, "{v:?} {task}: encoder bytes differ");
        assert_eq!(one.2, two.2, "{v:?} {task}: metrics differ");
    }
}

/// Regression (issue 6): an LPC head explores at the Stage I posterior's scale, σ₀ = e^−1, not
/// at the prior's σ = 1, which drove the waypoint policy 41.8 % out of the experts' support.
#[test]
fn lpc_head_starts_at_the_posterior_scale() {
    let dir = tempfile::tempdir().expect("tempdir");
    stage2_once(dir.path(), "lpc", Variant::Lpc, "waypoint");
    let text = std::fs::read_to_string(dir.path().join("lpc").join("checkpoint.json"))
        .expect("checkpoint");
    let agent = serde_json::from_str::<ppo::Stage2Checkpoint>(&text)
        .expect("checkpoint")
        .agent;
    assert_eq!(agent.log_std.len(), 2);
    // Two tiny PPO iterations move it by at most a few lr steps.
    assert!(
        agent
            .log_std
            .iter()
            .all(|s| (s - ppo::LPC_INIT_LOG_STD).abs() < 0.05),
        "log-std {:?}",
        agent.log_std
    );
    assert!(
        (ppo::LPC_INIT_LOG_STD + 1.0).abs() < 1e-6,
        "the model cards' σ₀ = e^−1"
    );
}

/// `rewards.out_of_support`: Stage II charges each step whose decoded command is outside the
/// controller's support, logs the term and the share, and a weight of 0 leaves the run as it was
/// (no share logged, the term 0).
#[test]
fn the_out_of_support_term_is_charged_per_step_outside_the_support() {
    let dir = tempfile::tempdir().expect("tempdir");
    let params = dir.path().join("ood.yaml");
    std::fs::write(&params, "rewards:\n  out_of_support: -0.5\n").expect("params");
    let params = params.to_str().unwrap_or_default();
    let metric = |metrics: &str, key: &str| -> Vec<f64> {
        metrics
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("json"))
            .filter_map(|v| v[key].as_f64())
            .collect()
    };
    for v in [Variant::Lpc, Variant::VqLpc] {
        let (_, _, charged) = stage2_on(
            dir.path(),
            &format!("{v:?}-ood"),
            v,
            "waypoint",
            "native",
            "sparse",
            &["--task-params", params],
        );
        let share = metric(&charged, "charts/out_of_support_rate");
        let term = metric(&charged, "rewards/out_of_support");
        assert_eq!(share.len(), 2, "{v:?}: the share per iteration");
        // The fixture's decoder and its six expert actions: most of its commands are outside.
        assert!(share.iter().all(|s| *s > 0.0), "{v:?}: share {share:?}");
        for (s, t) in share.iter().zip(&term) {
            assert!(
                (t - (-0.5 * s)).abs() < 1e-6,
                "{v:?}: term {t} for share {s}"
            );
        }
        let (_, _, off) = stage2_once(dir.path(), &format!("{v:?}-off"), v, "waypoint");
        assert!(metric(&off, "charts/out_of_support_rate").is_empty());
        assert!(metric(&off, "rewards/out_of_support")
            .iter()
            .all(|t| *t == 0.0));
    }
}
