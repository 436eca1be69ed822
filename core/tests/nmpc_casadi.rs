//! The NMPC against CasADi + IPOPT (`tests/python/nmpc_casadi.py`, the venv of
//! `tests/setup_python.sh`; `PHANTOM_PYTHON` overrides its path): the same OCP built
//! independently, problems and solutions exchanged as JSON.
//!
//! - 120 random problems: our SQP iterated to convergence reaches IPOPT's optimal cost within
//!   1% (both costs by the same formula, which both sides evaluate on our solution to check
//!   they agree), and our solution satisfies CasADi's discretized dynamics.
//! - Closed loop on three paths: RTI's mean lateral error is within 5% of IPOPT solved to
//!   convergence at every step.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::PathBuf;
use std::process::Command;

use phantom_core::expert::{
    ocp_cost, LagModel, NmpcExpert, NmpcSettings, Ocp, RefPoint, ReferencePath, RobotState,
    Trajectory,
};
use serde_json::{json, Value};

#[path = "../../tests/support/venv.rs"]
mod venv;
use venv::{python, repo};

/// Runs `nmpc_casadi.py MODE` on `input`, returns its output.
fn casadi(mode: &str, input: &Value) -> Value {
    let dir = tempfile_dir();
    let (src, dst) = (
        dir.join(format!("{mode}_in.json")),
        dir.join(format!("{mode}_out.json")),
    );
    std::fs::write(&src, serde_json::to_vec(input).unwrap()).unwrap();
    let out = Command::new(python())
        .arg(repo().join("tests/python/nmpc_casadi.py"))
        .args([mode.as_ref(), src.as_os_str(), dst.as_os_str()])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "nmpc_casadi.py {mode} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(&dst).unwrap()).unwrap()
}

fn tempfile_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("phantom_nmpc_casadi_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// SplitMix64: a seeded generator, so the problems are the same every run.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn ref_json(r: &[RefPoint]) -> Value {
    json!(r
        .iter()
        .map(|p| [p.x_m, p.y_m, p.theta_rad, p.v_m_s])
        .collect::<Vec<_>>())
}

fn traj_json(t: &Trajectory) -> (Value, Value) {
    (json!(t.x), json!(t.u))
}

/// A random polyline: three segments of 1..3 m, each turning up to ±100° from the last.
fn random_waypoints(rng: &mut Rng) -> Vec<[f64; 2]> {
    let mut wp = vec![[0.0, 0.0]];
    let mut heading = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
    for _ in 0..3 {
        let len = rng.uniform(1.0, 3.0);
        let last = wp[wp.len() - 1];
        wp.push([last[0] + len * heading.cos(), last[1] + len * heading.sin()]);
        heading += rng.uniform(-1.75, 1.75);
    }
    wp
}

#[test]
fn converged_sqp_reaches_ipopt_optimum_and_rti_tracks_like_ipopt() {
    // The QP time limit guards the real-time loop; here (debug build, shared machine) it
    // would only turn load into spurious failures.
    let settings = NmpcSettings {
        qp_time_limit_s: 10.0,
        ..NmpcSettings::default()
    };
    let mut ocp = Ocp::new(&settings).expect("qp");
    let mut rng = Rng(0x5EED_0005);
    let mut problems = Vec::new();
    let mut rust_costs = Vec::new();
    for _ in 0..120 {
        let wp = random_waypoints(&mut rng);
        let path =
            ReferencePath::from_waypoints(&wp, settings.reference_spacing_m(), settings.v_ref_m_s)
                .expect("path");
        let start = path.points()[0];
        let x0 = [
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.5, 0.5),
            start.theta_rad + rng.uniform(-1.5, 1.5),
            rng.uniform(0.0, 1.0),
            rng.uniform(-1.0, 1.0),
        ];
        let u_prev = [rng.uniform(0.0, 1.0), rng.uniform(-1.0, 1.0)];
        let cursor = path.project(x0[0], x0[1], 0, settings.projection_lookahead);
        let mut window = Vec::new();
        path.window(cursor, settings.horizon + 1, x0[2], &mut window);
        let guess = Trajectory::from_reference(&x0, &window);
        let mut sol = guess.clone();
        let out = ocp.solve(&x0, &u_prev, &window, &mut sol, 100, 1e-9);
        assert!(
            out.failure.is_none() && out.converged,
            "problem {}: {out:?}",
            problems.len()
        );
        let cost = ocp_cost(&settings, &u_prev, &window, &sol);
        rust_costs.push(cost);
        let (gx, gu) = traj_json(&guess);
        let (rx, ru) = traj_json(&sol);
        problems.push(json!({
            "x0": x0, "u_prev": u_prev, "reference": ref_json(&window),
            "guess_x": gx, "guess_u": gu, "rust_x": rx, "rust_u": ru, "rust_cost": cost,
        }));
    }

    // Closed loop: RTI (the expert as deployed) on three paths, plant = the model with a
    // finer position quadrature.
    let plant_substeps = 4;
    let model = LagModel::new(settings.model.clone());
    let paths: [(Vec<[f64; 2]>, [f64; 5]); 3] = [
        (vec![[0.0, 0.0], [10.0, 0.0]], [0.0, 0.5, 0.3, 0.0, 0.0]),
        (
            vec![[0.0, 0.0], [4.0, 0.0], [4.0, 6.0]],
            [-0.2, -0.3, 0.0, 0.0, 0.0],
        ),
        (
            vec![[0.0, 0.0], [2.0, 1.0], [4.0, -1.0], [6.0, 1.0], [8.0, -1.0]],
            [0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    ];
    let steps = 60;
    let mut cases = Vec::new();
    for (wp, x_init) in &paths {
        let mut e = NmpcExpert::new(&settings).expect("expert");
        e.set_waypoints(wp).expect("path");
        let mut x = *x_init;
        let mut positions = Vec::new();
        for i in 0..steps {
            let o = e.step(&RobotState::from_array(&x), i as u64 * 200_000_000);
            assert!(!o.status.is_braking(), "step {i}: {}", o.status);
            x = model.step(&x, &[o.v_m_s, o.omega_rad_s], settings.dt_s, plant_substeps);
            positions.push([x[0], x[1]]);
        }
        let points = e.path().expect("path").points();
        cases.push(json!({
            "waypoints": wp, "points": ref_json(points), "x_init": x_init, "steps": steps,
            "rust_positions": positions,
        }));
    }

    let s = serde_json::to_value(&settings).unwrap();
    let opt = casadi("optimum", &json!({"settings": s, "problems": problems}));
    let mut worst_rel: f64 = f64::NEG_INFINITY;
    let mut best_rel: f64 = f64::INFINITY;
    for (i, (r, &ours)) in opt["results"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&rust_costs)
        .enumerate()
    {
        let ipopt = r["ipopt_cost"].as_f64().unwrap();
        let here = r["rust_cost_here"].as_f64().unwrap();
        assert!(
            (here - ours).abs() <= 1e-9 * ours.max(1.0),
            "problem {i}: the two cost formulas disagree ({ours} vs {here})"
        );
        let res = r["rust_dynamics_residual"].as_f64().unwrap();
        assert!(
            res < 1e-6,
            "problem {i}: our solution violates CasADi's dynamics by {res}"
        );
        assert!(r["ipopt_dynamics_residual"].as_f64().unwrap() < 1e-6);
        let rel = (ours - ipopt) / ipopt;
        worst_rel = worst_rel.max(rel);
        best_rel = best_rel.min(rel);
        assert!(
            rel <= 0.01,
            "problem {i}: our cost {ours} is {:.3}% above IPOPT's {ipopt}",
            100.0 * rel
        );
    }
    eprintln!(
        "120 problems: (ours − IPOPT)/IPOPT in [{:.2e}, {:.2e}]",
        best_rel, worst_rel
    );

    let cl = casadi(
        "closed_loop",
        &json!({"settings": s, "plant_substeps": plant_substeps, "cases": cases}),
    );
    for (i, r) in cl["results"].as_array().unwrap().iter().enumerate() {
        let (ip, ru) = (
            r["ipopt_mean_lateral_m"].as_f64().unwrap(),
            r["rust_mean_lateral_m"].as_f64().unwrap(),
        );
        eprintln!("path {i}: mean lateral error RTI {ru:.4} m, IPOPT every step {ip:.4} m");
        assert!(
            ru <= 1.05 * ip,
            "path {i}: RTI {ru} m vs IPOPT {ip} m (> 5% worse)"
        );
    }
}
