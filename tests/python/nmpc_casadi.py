"""The NMPC's optimal control problem rebuilt with CasADi, as an independent peer of
phantom_core::expert (core/src/expert/mod.rs states the OCP).

Same model (unicycle + first-order input lag, exact lag and the same quadrature), cost, constraints,
horizon and multiple-shooting discretization, solved by CasADi's solvers. Problems and
solutions are exchanged with the Rust side as JSON.

  nmpc_casadi.py optimum IN.json OUT.json      IPOPT optimum of each problem, and the cost of
                                               the Rust solution by the same formula
  nmpc_casadi.py closed_loop IN.json OUT.json  IPOPT solved to convergence every control step,
                                               in closed loop; mean lateral error of it and of
                                               the Rust trajectory given
  nmpc_casadi.py bench IN.json OUT.json        step times of sqpmethod (1 iteration, qrqp),
                                               fatrop and IPOPT on the same problems
"""
import json
import math
import sys
import time

import casadi as ca
import numpy as np


def _moments(r):
    """m_k(r) = integral of s^k e^(-r s) over [0, 1], k = 0, 1, 2 (r = inf gives 0), by
    numerical quadrature (independent of the closed forms on the Rust side)."""
    if math.isinf(r):
        return [0.0, 0.0, 0.0]
    # Gauss-Legendre on [0, 1], 40 nodes: exact to rounding for these smooth integrands.
    nodes, weights = np.polynomial.legendre.leggauss(40)
    s_ = 0.5 * (nodes + 1.0)
    w_ = 0.5 * weights
    return [float(np.sum(w_ * s_**k * np.exp(-r * s_))) for k in range(3)]


def model_step(s, x, u):
    """F(x, u) over dt (works on casadi or numpy values): the command map (gain, bias,
    asymmetry, speed slip), then `integrator_substeps` substeps of the exact first-order lag
    and heading, the position by Simpson's rule with the exponential part of v integrated
    against the quadratic interpolant of cos/sin(theta) (core/src/expert/model.rs)."""
    m = s["model"]
    assert m.get("delay_s", 0.0) == 0.0, "the CasADi peer has no transport delay"
    tv, tw, g = m["tau_v_s"], m["tau_omega_s"], m["omega_gain"]
    bias, asym, slip = m.get("yaw_bias_rad_s", 0.0), m.get("omega_per_v_rad_m", 0.0), m.get("speed_slip_s_m", 0.0)
    sym = isinstance(x, (ca.MX, ca.SX)) or isinstance(u, (ca.MX, ca.SX))
    cos, sin, fabs = (ca.cos, ca.sin, ca.fabs) if sym else (np.cos, np.sin, np.abs)
    av = u[0] * (1.0 - slip * fabs(u[0]))
    aw = g * u[1] + bias + asym * u[0]
    n = s["integrator_substeps"]
    h = s["dt_s"] / n

    def decay(t, tau):
        return math.exp(-t / tau) if tau > 0 else 0.0

    def phi(t, tau):
        # tau (1 - e^(-t/tau)), by quadrature of e^(-s/tau) over [0, t].
        return t * _moments(t / tau)[0] if tau > 0 else 0.0

    m0, m1, m2 = _moments(h / tv if tv > 0 else math.inf)
    mu = [2 * m2 - 3 * m1 + m0, 4 * (m1 - m2), 2 * m2 - m1]
    simpson = [1 / 6, 4 / 6, 1 / 6]
    x = [x[i] for i in range(5)]
    for _ in range(n):
        dv0, dw0 = x[3] - av, x[4] - aw
        px, py = x[0], x[1]
        th = None
        for i, t in enumerate([0.0, 0.5 * h, h]):
            th = x[2] + aw * t + dw0 * phi(t, tw)
            w = h * (av * simpson[i] + dv0 * mu[i])
            px = px + w * cos(th)
            py = py + w * sin(th)
        x = [px, py, th, av + dv0 * decay(h, tv), aw + dw0 * decay(h, tw)]
    return x


def cost(s, u_prev, ref, X, U):
    """The OCP cost; X is (N+1)×5, U is N×2, ref is (N+1)×4 (x, y, θ, v). Same formula as
    phantom_core::expert::ocp_cost. Works on numpy arrays or casadi expressions."""
    n = len(U)
    j = 0
    prev = u_prev
    for k in range(n + 1):
        x, r = X[k], ref[k]
        pos = (x[0] - r[0]) ** 2 + (x[1] - r[1]) ** 2
        head = (x[2] - r[2]) ** 2
        speed = (x[3] - r[3]) ** 2
        if k == n:
            j += s["w_terminal_position"] * pos + s["w_terminal_heading"] * head + s["w_terminal_speed"] * speed
        else:
            u = U[k]
            j += s["w_position"] * pos + s["w_heading"] * head + s["w_speed"] * speed
            j += s["w_v_cmd"] * (u[0] - r[3]) ** 2 + s["w_omega_cmd"] * u[1] ** 2
            j += s["w_dv_cmd"] * (u[0] - prev[0]) ** 2 + s["w_domega_cmd"] * (u[1] - prev[1]) ** 2
            prev = u
    return j


def build(s, solver):
    """A casadi Function (x0, u_prev, ref 4×(N+1), X guess 5×(N+1), U guess 2×N) → (X, U).

    For fatrop the previous input is carried as two extra states (p_{k+1} = u_k) so the rate
    constraint is stage-local, which fatrop's OCP structure needs; the problem is the same."""
    n = s["horizon"]
    aug = solver == "fatrop"
    nxa = 7 if aug else 5
    opti = ca.Opti()
    x0p, upp, R = opti.parameter(5), opti.parameter(2), opti.parameter(4, n + 1)
    Z, U = [], []
    for k in range(n + 1):
        Z.append(opti.variable(nxa))
        if k < n:
            U.append(opti.variable(2))
    X = [z[:5] for z in Z]
    lb = [s["v_min_m_s"], -s["omega_max_rad_s"]]
    ub = [s["v_max_m_s"], s["omega_max_rad_s"]]
    du = [s["max_accel_m_s2"] * s["dt_s"], s["max_angular_accel_rad_s2"] * s["dt_s"]]
    # Per stage: the gap-closing constraint first, then the stage's path constraints (the
    # order fatrop's structure detection needs; the other solvers do not care).
    for k in range(n):
        nxt = ca.vertcat(*model_step(s, Z[k][:5], U[k]))
        opti.subject_to(Z[k + 1] == (ca.vertcat(nxt, U[k]) if aug else nxt))
        if k == 0:
            opti.subject_to(Z[0] == (ca.vertcat(x0p, upp) if aug else x0p))
        prev = Z[k][5:7] if aug else (upp if k == 0 else U[k - 1])
        for j in range(2):
            opti.subject_to(opti.bounded(lb[j], U[k][j], ub[j]))
            opti.subject_to(opti.bounded(-du[j], U[k][j] - prev[j], du[j]))
    ref = [R[:, k] for k in range(n + 1)]
    opti.minimize(cost(s, upp, ref, X, U))
    quiet = {"print_time": False, "expand": True, "error_on_fail": False}
    if solver == "ipopt":
        opts = {"print_level": 0, "sb": "yes", "tol": 1e-10, "acceptable_tol": 1e-9}
        opti.solver("ipopt", quiet, opts)
    elif solver == "fatrop":
        opti.solver("fatrop", {**quiet, "structure_detection": "auto"}, {"print_level": 0, "tol": 1e-8})
    elif solver == "rti":
        opti.solver(
            "sqpmethod",
            {
                **quiet,
                "qpsol": "qrqp",
                "max_iter": 1,
                "max_iter_ls": 0,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            },
        )
    else:
        raise ValueError(solver)
    # Decision variables as inputs are their initial guesses.
    f = opti.to_function("ocp", [x0p, upp, R] + Z + U, [ca.horzcat(*X), ca.horzcat(*U)])

    def call(x0, u_prev, ref, xg, ug):
        zg = [np.concatenate([xg[k], (u_prev if k == 0 else ug[k - 1])]) if aug else xg[k] for k in range(n + 1)]
        out = f(x0, u_prev, np.asarray(ref).T, *zg, *ug)
        return np.asarray(out[0]).T, np.asarray(out[1]).T

    return call


def dynamics_residual(s, X, U):
    return max(
        max(abs(a - b) for a, b in zip(model_step(s, X[k], U[k]), X[k + 1])) for k in range(len(U))
    )


def optimum(data):
    s = data["settings"]
    solve = build(s, "ipopt")
    out = []
    for p in data["problems"]:
        X, U = solve(p["x0"], p["u_prev"], p["reference"], p["guess_x"], p["guess_u"])
        out.append(
            {
                "ipopt_cost": float(cost(s, p["u_prev"], p["reference"], X, U)),
                "ipopt_dynamics_residual": float(dynamics_residual(s, X, U)),
                "rust_cost_here": float(cost(s, p["u_prev"], p["reference"], p["rust_x"], p["rust_u"])),
                "rust_dynamics_residual": float(dynamics_residual(s, p["rust_x"], p["rust_u"])),
            }
        )
    return {"results": out}


def project(points, x, y, frm, lookahead):
    last = len(points) - 1
    frm = min(frm, last)
    to = min(frm + lookahead, last)
    best, best_d2 = frm, math.inf
    for i in range(frm, to + 1):
        d2 = (points[i][0] - x) ** 2 + (points[i][1] - y) ** 2
        if d2 < best_d2:
            best, best_d2 = i, d2
    return best


def window(points, start, length, theta_near):
    last = len(points) - 1
    first = points[min(start, last)][2]
    shift = 2 * math.pi * round((theta_near - first) / (2 * math.pi))
    return [[p[0], p[1], p[2] + shift, p[3]] for p in (points[min(start + k, last)] for k in range(length))]


def lateral_error(waypoints, x, y):
    best = math.inf
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        dx, dy = b[0] - a[0], b[1] - a[1]
        t = max(0.0, min(1.0, ((x - a[0]) * dx + (y - a[1]) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - a[0] - t * dx, y - a[1] - t * dy))
    return best


def closed_loop(data):
    """IPOPT to convergence every step, with the Rust expert's reference handling, warm start
    (shifted previous solution) and output limiting; the plant is the model with
    `plant_substeps` substeps."""
    s = data["settings"]
    n = s["horizon"]
    solve = build(s, "ipopt")
    plant = dict(s, integrator_substeps=data["plant_substeps"])
    du = [s["max_accel_m_s2"] * s["dt_s"], s["max_angular_accel_rad_s2"] * s["dt_s"]]
    out = []
    for case in data["cases"]:
        pts = case["points"]
        x = list(case["x_init"])
        u_last = [0.0, 0.0]
        cursor, guess = 0, None
        traj = []
        for _ in range(case["steps"]):
            cursor = project(pts, x[0], x[1], cursor, s["projection_lookahead"])
            ref = window(pts, cursor, n + 1, x[2])
            if guess is None:
                xg = [[r[0], r[1], r[2], r[3], 0.0] for r in ref]
                xg[0] = list(x)
                ug = [[r[3], 0.0] for r in ref[:n]]
            else:
                X, U = guess
                xg = [list(X[k]) for k in range(1, n + 1)] + [model_step(s, X[n], U[n - 1])]
                ug = [list(U[k]) for k in range(1, n)] + [list(U[n - 1])]
                turns = round((x[2] - xg[0][2]) / (2 * math.pi))
                for r in xg:
                    r[2] += turns * 2 * math.pi
                xg[0] = list(x)
            X, U = solve(x, u_last, ref, np.array(xg, dtype=float), np.array(ug, dtype=float))
            guess = (X, U)
            u = [
                min(max(U[0][0], u_last[0] - du[0], s["v_min_m_s"]), u_last[0] + du[0], s["v_max_m_s"]),
                min(max(U[0][1], u_last[1] - du[1], -s["omega_max_rad_s"]), u_last[1] + du[1], s["omega_max_rad_s"]),
            ]
            u_last = u
            x = [float(v) for v in model_step(plant, np.array(x), u)]
            traj.append(x[:2])
        wps = case["waypoints"]
        ip = float(np.mean([lateral_error(wps, *p) for p in traj]))
        ru = float(np.mean([lateral_error(wps, *p) for p in case["rust_positions"]]))
        out.append({"ipopt_mean_lateral_m": ip, "rust_mean_lateral_m": ru})
    return {"results": out}


def bench(data):
    s0 = data["settings"]
    out = {}
    for group in data["groups"]:
        s = dict(s0, horizon=group["horizon"])
        res = {}
        for name in ["rti", "fatrop", "ipopt"]:
            solve = build(s, name)
            for p in group["problems"][:3]:  # warm-up (JIT-free, but first calls allocate)
                solve(p["x0"], p["u_prev"], p["reference"], p["guess_x"], p["guess_u"])
            times, costs = [], []
            for p in group["problems"]:
                t = time.perf_counter()
                X, U = solve(p["x0"], p["u_prev"], p["reference"], p["guess_x"], p["guess_u"])
                times.append(time.perf_counter() - t)
                costs.append(float(cost(s, p["u_prev"], p["reference"], X, U)))
            res[name] = {"times_s": times, "costs": costs}
        out[str(group["horizon"])] = res
    return out


def main():
    mode, src, dst = sys.argv[1:4]
    with open(src) as f:
        data = json.load(f)
    result = {"optimum": optimum, "closed_loop": closed_loop, "bench": bench}[mode](data)
    with open(dst, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
