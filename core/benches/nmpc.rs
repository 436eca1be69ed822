//! NMPC step time: our RTI step (one clarabel QP, in place) at N = 20 and N = 50, against
//! CasADi on the same problems — `sqpmethod` with one iteration and `qrqp` (CasADi's RTI),
//! `fatrop` and IPOPT solved to convergence — timed by `tests/python/nmpc_casadi.py bench`
//! in the same run. Our SQP to convergence is timed too.
//!
//! `cargo bench -p phantom_core --bench nmpc` (`PHANTOM_PYTHON` overrides the venv python).
//! The problems are the states of a closed loop of our RTI expert along an S-shaped path,
//! each with the warm start the expert used (the previous solution shifted by one stage).
//! CasADi's times are of a call of an `Opti.to_function` function from Python, so they include
//! ~tens of µs of call overhead; ours include the reference window and the linearization.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use phantom_core::expert::{
    LagModel, NmpcExpert, NmpcSettings, Ocp, RobotState, SqpMode, Trajectory,
};
use serde_json::{json, Value};

/// Closed-loop steps and CasADi problems at the figure's budget; 30 and 20 under
/// `PHANTOM_FIGURE_BUDGET=small` (`phantom figures --check`: the block's shape, not its numbers).
fn budget() -> (usize, usize) {
    if std::env::var("PHANTOM_FIGURE_BUDGET").is_ok_and(|b| b == "small") {
        (30, 20)
    } else {
        (300, 200)
    }
}

fn percentile(v: &[f64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn waypoints() -> Vec<[f64; 2]> {
    (0..=40)
        .map(|i| {
            let x = i as f64;
            [x, 1.5 * (0.4 * x).sin()]
        })
        .collect()
}

struct Problem {
    x0: [f64; 5],
    u_prev: [f64; 2],
    reference: Vec<[f64; 4]>,
    guess: Trajectory,
}

/// Closed loop of the RTI expert; returns each step's time and problem.
fn closed_loop(settings: &NmpcSettings) -> (Vec<f64>, Vec<Problem>) {
    let model = LagModel::new(settings.model.clone());
    let mut e = NmpcExpert::new(settings).expect("expert");
    e.set_waypoints(&waypoints()).expect("path");
    let mut x = [0.0, 0.2, 0.0, 0.0, 0.0];
    let mut u_prev = [0.0, 0.0];
    let (mut times, mut problems) = (Vec::new(), Vec::new());
    for i in 0..budget().0 {
        let guess = e.prediction().map(|p| {
            let mut g = p.clone();
            g.shift(&model, settings.dt_s, settings.integrator_substeps);
            g.x[0] = x;
            g
        });
        let t = Instant::now();
        let o = e.step(&RobotState::from_array(&x), i as u64 * 200_000_000);
        times.push(t.elapsed().as_secs_f64());
        if o.status.is_braking() {
            // Only a QP time limit is expected, when the shared machine deschedules us.
            eprintln!("N = {}, step {i}: {}", settings.horizon, o.status);
        }
        let reference: Vec<[f64; 4]> = e
            .reference_window()
            .iter()
            .map(|r| [r.x_m, r.y_m, r.theta_rad, r.v_m_s])
            .collect();
        if let Some(guess) = guess {
            problems.push(Problem {
                x0: x,
                u_prev,
                reference,
                guess,
            });
        }
        u_prev = [o.v_m_s, o.omega_rad_s];
        x = model.step(&x, &u_prev, settings.dt_s, 4);
    }
    (times, problems)
}

fn main() {
    let python = std::env::var_os("PHANTOM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
    let base = NmpcSettings::default();
    let mut groups = Vec::new();
    let mut ours = Vec::new();
    for horizon in [20usize, 50] {
        let s = NmpcSettings {
            horizon,
            ..base.clone()
        };
        // Three closed loops; the first warms caches and the allocator.
        let mut rti = Vec::new();
        let mut problems = Vec::new();
        for round in 0..3 {
            let (t, p) = closed_loop(&s);
            if round > 0 {
                rti.extend(t);
            }
            problems = p;
        }
        // Our SQP to convergence from the same warm starts.
        let conv_settings = NmpcSettings {
            mode: SqpMode::Converge,
            ..s.clone()
        };
        let mut ocp = Ocp::new(&conv_settings).expect("qp");
        let mut conv = Vec::new();
        let mut iters = 0;
        for p in &problems {
            let reference: Vec<_> = p
                .reference
                .iter()
                .map(|r| phantom_core::expert::RefPoint {
                    x_m: r[0],
                    y_m: r[1],
                    theta_rad: r[2],
                    v_m_s: r[3],
                })
                .collect();
            let mut traj = p.guess.clone();
            let t = Instant::now();
            let out = ocp.solve(&p.x0, &p.u_prev, &reference, &mut traj, 50, 1e-7);
            conv.push(t.elapsed().as_secs_f64());
            assert!(out.failure.is_none());
            iters += out.sqp_iterations;
        }
        let mean_iters = iters as f64 / problems.len() as f64;
        let sample: Vec<Value> = problems
            .iter()
            .take(budget().1)
            .map(|p| {
                json!({"x0": p.x0, "u_prev": p.u_prev, "reference": p.reference,
                       "guess_x": p.guess.x, "guess_u": p.guess.u})
            })
            .collect();
        groups.push(json!({"horizon": horizon, "problems": sample}));
        ours.push((horizon, rti, conv, mean_iters));
    }
    let dir = std::env::temp_dir().join(format!("phantom_nmpc_bench_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (src, dst) = (dir.join("bench_in.json"), dir.join("bench_out.json"));
    let input = json!({"settings": serde_json::to_value(&base).unwrap(), "groups": groups});
    std::fs::write(&src, serde_json::to_vec(&input).unwrap()).unwrap();
    let out = Command::new(&python)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/python/nmpc_casadi.py"))
        .arg("bench")
        .arg(&src)
        .arg(&dst)
        .output();
    let casadi: Option<Value> = match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&std::fs::read(&dst).unwrap()).ok(),
        Ok(o) => {
            eprintln!(
                "nmpc_casadi.py bench failed:\n{}",
                String::from_utf8_lossy(&o.stderr)
            );
            None
        }
        Err(e) => {
            eprintln!(
                "cannot run {}: {e} (tests/setup_python.sh creates it)",
                python.display()
            );
            None
        }
    };
    println!("NMPC step time, ms (p50 / p99); ratio = their p50 / our RTI p50");
    for (horizon, rti, conv, mean_iters) in &ours {
        let (r50, r99) = (percentile(rti, 0.5), percentile(rti, 0.99));
        println!(
            "N = {horizon}: ours RTI (clarabel)          {:8.3} / {:8.3}   ({} steps)",
            1e3 * r50,
            1e3 * r99,
            rti.len()
        );
        println!(
            "N = {horizon}: ours SQP converged           {:8.3} / {:8.3}   ratio {:6.2}  ({mean_iters:.1} QPs/step)",
            1e3 * percentile(conv, 0.5),
            1e3 * percentile(conv, 0.99),
            percentile(conv, 0.5) / r50
        );
        let Some(c) = casadi.as_ref().and_then(|c| c.get(horizon.to_string())) else {
            continue;
        };
        for (name, label) in [
            ("rti", "CasADi sqpmethod 1 it, qrqp"),
            ("fatrop", "CasADi fatrop converged  "),
            ("ipopt", "CasADi IPOPT converged   "),
        ] {
            let t: Vec<f64> = c[name]["times_s"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(Value::as_f64)
                .collect();
            println!(
                "N = {horizon}: {label}    {:8.3} / {:8.3}   ratio {:6.2}",
                1e3 * percentile(&t, 0.5),
                1e3 * percentile(&t, 0.99),
                percentile(&t, 0.5) / r50
            );
        }
    }
}
