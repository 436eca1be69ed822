//! The NMPC's optimal control problem as one sparse QP per SQP iteration, on one persistent
//! clarabel solver whose data is overwritten in place.
//!
//! Variables, stage-ordered: `z = (x₀, u₀, x₁, u₁, …, x_{N−1}, u_{N−1}, x_N)`, 7N + 5 of them.
//! The cost (module docs of [`super`]) is quadratic in `z`, so `P` is constant and only `q`
//! (the reference) changes; linearizing the dynamics at `z̄` gives the rows
//! `x_{k+1} − A_k x_k − B_k u_k = F(x̄_k, ū_k) − A_k x̄_k − B_k ū_k`, so `A`'s Jacobian entries
//! and `b` change every iteration, always in the same sparsity pattern (every entry of each
//! `[A_k B_k]` is stored, zero or not). Presolve is off (it would drop rows and change the
//! pattern, and then clarabel refuses updates).
//!
//! A transport delay `d = (n_d + f)·dt` ([`super::LagModelParams::delay_intervals`]) shifts the
//! inputs: interval k is driven by `u_{k−n_d−1}` for its first `f·dt` and by `u_{k−n_d}` after
//! ([`LagModel::interval`]), so `B_k` has two blocks. An input with a negative index was sent
//! before this step (the caller's `past`, newest first): a constant, folded into `b`. The
//! last `n_d` inputs act beyond the horizon; only their cost and rate rows hold them.
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SupportedConeT, ZeroConeT,
};

use super::model::{Input, LagModel, State, NU, NX};
use super::reference::RefPoint;
use super::settings::NmpcSettings;
use super::status::{QpFailure, SqpOutcome};

/// Variables per stage (x and u).
const NZ_STAGE: usize = NX + NU;
/// Columns of an interval's Jacobian: x, the newer input, the older one (a delay's lead).
const NZ_INTERVAL: usize = NX + 2 * NU;

/// A state and input trajectory over the horizon: `x` has N + 1 entries, `u` has N.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// States `x₀ … x_N`.
    pub x: Vec<State>,
    /// Inputs `u₀ … u_{N−1}`.
    pub u: Vec<Input>,
}

impl Trajectory {
    /// The cold-start guess: the reference itself (`x_k = (r_k, θ_k, v_k, 0)`,
    /// `u_k = (v_k, 0)`), with `x₀` the measured state.
    pub fn from_reference(x0: &State, reference: &[RefPoint]) -> Self {
        let n = reference.len().saturating_sub(1);
        let mut x: Vec<State> = reference
            .iter()
            .map(|r| [r.x_m, r.y_m, r.theta_rad, r.v_m_s, 0.0])
            .collect();
        if let Some(first) = x.first_mut() {
            *first = *x0;
        }
        let u = reference[..n].iter().map(|r| [r.v_m_s, 0.0]).collect();
        Self { x, u }
    }

    /// Advances the trajectory one stage (the warm start of the next control step): drops
    /// `x₀, u₀`, repeats the last input and extends the states with the model.
    pub fn shift(&mut self, model: &LagModel, dt_s: f64, substeps: usize) {
        if self.u.is_empty() {
            return;
        }
        self.x.rotate_left(1);
        self.u.rotate_left(1);
        let n = self.u.len();
        if n >= 2 {
            self.u[n - 1] = self.u[n - 2];
        }
        self.x[n] = model.step(&self.x[n - 1], &self.u[n - 1], dt_s, substeps);
    }
}

/// The OCP cost of `traj` for a start `u_prev` and a reference of N + 1 samples (the
/// formula of the module docs of [`super`], evaluated directly, not through `P` and `q`).
#[allow(clippy::needless_range_loop)] // k indexes x, u and the reference together.
pub fn ocp_cost(
    s: &NmpcSettings,
    u_prev: &Input,
    reference: &[RefPoint],
    traj: &Trajectory,
) -> f64 {
    let n = traj.u.len();
    let mut j = 0.0;
    let mut prev = *u_prev;
    for k in 0..=n {
        let (x, r) = (&traj.x[k], &reference[k]);
        let pos = (x[0] - r.x_m).powi(2) + (x[1] - r.y_m).powi(2);
        let head = (x[2] - r.theta_rad).powi(2);
        let speed = (x[3] - r.v_m_s).powi(2);
        if k == n {
            j += s.w_terminal_position * pos
                + s.w_terminal_heading * head
                + s.w_terminal_speed * speed;
        } else {
            let u = &traj.u[k];
            j += s.w_position * pos + s.w_heading * head + s.w_speed * speed;
            j += s.w_v_cmd * (u[0] - r.v_m_s).powi(2) + s.w_omega_cmd * u[1].powi(2);
            j += s.w_dv_cmd * (u[0] - prev[0]).powi(2) + s.w_domega_cmd * (u[1] - prev[1]).powi(2);
            prev = *u;
        }
    }
    j
}

/// The QP machinery: layout, the persistent solver and its data.
pub struct Ocp {
    settings: NmpcSettings,
    model: LagModel,
    n: usize,
    solver: DefaultSolver<f64>,
    /// A's values, in the solver's CSC order.
    a_nz: Vec<f64>,
    /// For stage k, row r, column c of `[A_k B_k^new B_k^old]`: index into `a_nz`
    /// (k·45 + r·9 + c), or `None` where that input is a constant (sent before this step, or no
    /// lead).
    jac_slot: Vec<Option<usize>>,
    /// Whole intervals of transport delay, n_d.
    delay_steps: usize,
    /// The part of an interval the older input drives, f·dt, s.
    lead_s: f64,
    q: Vec<f64>,
    b: Vec<f64>,
    z: Vec<f64>,
}

impl std::fmt::Debug for Ocp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ocp")
            .field("horizon", &self.n)
            .field("variables", &self.z.len())
            .field("constraints", &self.b.len())
            .finish_non_exhaustive()
    }
}

fn xi(k: usize) -> usize {
    NZ_STAGE * k
}
fn ui(k: usize) -> usize {
    NZ_STAGE * k + NX
}

/// The inputs driving interval k under a delay of `delay_steps` whole intervals: the index of
/// the newer and of the older one (negative: sent before this step; the older is used only
/// with a lead).
fn interval_inputs(k: usize, delay_steps: usize) -> (isize, isize) {
    let new = k as isize - delay_steps as isize;
    (new, new - 1)
}

/// The input with index `j` of the plan `u`, or for `j < 0` the command sent `−j` steps ago
/// (`past` newest first; the oldest known stands in for older ones, rest before any).
fn input_at(u: &[Input], past: &[Input], j: isize) -> Input {
    if j >= 0 {
        u[j as usize]
    } else {
        let i = (-j - 1) as usize;
        past.get(i).or(past.last()).copied().unwrap_or([0.0; NU])
    }
}

/// Why the QP could not be built (a bug, or settings that slipped past `validate`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the NMPC QP could not be set up: {0}")]
pub struct OcpBuildError(pub String);

/// P (upper triangle) of the QP over `nz` variables and an `n`-interval horizon: ½zᵀPz
/// carries every squared term of the cost (stage and terminal tracking, effort, rate).
fn cost_hessian(s: &NmpcSettings, n: usize, nz: usize) -> CscMatrix<f64> {
    let (mut pr, mut pc, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    let stage_w = [s.w_position, s.w_position, s.w_heading, s.w_speed];
    let term_w = [
        s.w_terminal_position,
        s.w_terminal_position,
        s.w_terminal_heading,
        s.w_terminal_speed,
    ];
    let effort = [s.w_v_cmd, s.w_omega_cmd];
    let rate = [s.w_dv_cmd, s.w_domega_cmd];
    for k in 0..=n {
        let w = if k == n { &term_w } else { &stage_w };
        for (i, &wi) in w.iter().enumerate() {
            if wi > 0.0 {
                pr.push(xi(k) + i);
                pc.push(xi(k) + i);
                pv.push(2.0 * wi);
            }
        }
        if k == n {
            break;
        }
        for j in 0..NU {
            let rate_terms = if k + 1 < n { 2.0 } else { 1.0 };
            pr.push(ui(k) + j);
            pc.push(ui(k) + j);
            pv.push(2.0 * effort[j] + 2.0 * rate[j] * rate_terms);
            if k > 0 && rate[j] > 0.0 {
                pr.push(ui(k - 1) + j);
                pc.push(ui(k) + j);
                pv.push(-2.0 * rate[j]);
            }
        }
    }
    csc(nz, nz, &pr, &pc, &pv).0
}

/// Sorts triplets `(row, col)` into CSC order; returns the matrix and, for each triplet, the
/// index of its value in `nzval`.
fn csc(
    m: usize,
    n: usize,
    rows: &[usize],
    cols: &[usize],
    vals: &[f64],
) -> (CscMatrix<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by_key(|&t| (cols[t], rows[t]));
    let mut colptr = vec![0usize; n + 1];
    for &c in cols {
        colptr[c + 1] += 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let mut slot = vec![0usize; rows.len()];
    let mut rowval = Vec::with_capacity(rows.len());
    let mut nzval = Vec::with_capacity(rows.len());
    for (pos, &t) in order.iter().enumerate() {
        slot[t] = pos;
        rowval.push(rows[t]);
        nzval.push(vals[t]);
    }
    (CscMatrix::new(m, n, colptr, rowval, nzval), slot)
}

impl Ocp {
    /// Assembles the QP pattern for `settings` (validated by the caller) and creates the
    /// solver.
    pub fn new(settings: &NmpcSettings) -> Result<Self, OcpBuildError> {
        let s = settings.clone();
        let n = s.horizon;
        let model = LagModel::new(s.model.clone());
        let (delay_steps, frac) = s.model.delay_intervals(s.dt_s);
        let lead_s = frac * s.dt_s;
        let nz = NZ_STAGE * n + NX;
        let n_eq = NX * (n + 1);
        let m = n_eq + 8 * n;
        let bound_row = |k: usize, j: usize| n_eq + 4 * k + 2 * j;
        let rate_row = |k: usize, j: usize| n_eq + 4 * n + 4 * k + 2 * j;

        // A triplets; the dynamics Jacobian entries remember their triplet index.
        let (mut ar, mut ac, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut jac_trip = vec![None; n * NX * NZ_INTERVAL];
        let mut push = |r: usize, c: usize, v: f64| {
            ar.push(r);
            ac.push(c);
            av.push(v);
            ar.len() - 1
        };
        for i in 0..NX {
            push(i, xi(0) + i, 1.0);
        }
        for k in 0..n {
            let (new, old) = interval_inputs(k, delay_steps);
            for r in 0..NX {
                push(NX + NX * k + r, xi(k + 1) + r, 1.0);
                for c in 0..NZ_INTERVAL {
                    let col = if c < NX {
                        Some(xi(k) + c)
                    } else if c < NX + NU {
                        (new >= 0).then(|| ui(new as usize) + c - NX)
                    } else {
                        (old >= 0 && lead_s > 0.0).then(|| ui(old as usize) + c - NX - NU)
                    };
                    jac_trip[k * NX * NZ_INTERVAL + r * NZ_INTERVAL + c] =
                        col.map(|col| push(NX + NX * k + r, col, 0.0));
                }
            }
            for j in 0..NU {
                push(bound_row(k, j), ui(k) + j, 1.0);
                push(bound_row(k, j) + 1, ui(k) + j, -1.0);
                push(rate_row(k, j), ui(k) + j, 1.0);
                push(rate_row(k, j) + 1, ui(k) + j, -1.0);
                if k > 0 {
                    push(rate_row(k, j), ui(k - 1) + j, -1.0);
                    push(rate_row(k, j) + 1, ui(k - 1) + j, 1.0);
                }
            }
        }
        let (a, slot) = csc(m, nz, &ar, &ac, &av);
        let jac_slot: Vec<Option<usize>> = jac_trip.iter().map(|t| t.map(|t| slot[t])).collect();

        let p = cost_hessian(&s, n, nz);

        let mut b = vec![0.0; m];
        let ub = [s.v_max_m_s, s.omega_max_rad_s];
        let lb = [s.v_min_m_s, -s.omega_max_rad_s];
        let du = [s.dv_max_m_s(), s.domega_max_rad_s()];
        for k in 0..n {
            for j in 0..NU {
                b[bound_row(k, j)] = ub[j];
                b[bound_row(k, j) + 1] = -lb[j];
                b[rate_row(k, j)] = du[j];
                b[rate_row(k, j) + 1] = du[j];
            }
        }
        let cones: [SupportedConeT<f64>; 2] = [ZeroConeT(n_eq), NonnegativeConeT(8 * n)];
        let solver_settings = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            time_limit: s.qp_time_limit_s,
            max_iter: s.qp_max_iterations,
            ..DefaultSettings::default()
        };
        let mut ocp_a = a;
        // Equilibration is computed once, from the data given here, and kept by every update:
        // give it a representative linearization (moving and turning) rather than zeros.
        let x_rep = [0.0, 0.0, 0.7, s.v_ref_m_s, 0.5];
        let u_rep = [s.v_ref_m_s, 0.5];
        let (_, jac) = model.interval(
            &x_rep,
            &u_rep,
            &u_rep,
            lead_s,
            s.dt_s,
            s.integrator_substeps,
        );
        for k in 0..n {
            for r in 0..NX {
                for c in 0..NZ_INTERVAL {
                    if let Some(i) = jac_slot[k * NX * NZ_INTERVAL + r * NZ_INTERVAL + c] {
                        ocp_a.nzval[i] = -jac[r][c];
                    }
                }
            }
        }
        let q = vec![0.0; nz];
        let solver = DefaultSolver::new(&p, &q, &ocp_a, &b, &cones, solver_settings)
            .map_err(|e| OcpBuildError(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(OcpBuildError(
                "clarabel refuses in-place data updates".into(),
            ));
        }
        Ok(Self {
            a_nz: ocp_a.nzval,
            settings: s,
            model,
            n,
            solver,
            jac_slot,
            delay_steps,
            lead_s,
            q,
            b,
            z: vec![0.0; nz],
        })
    }

    /// The horizon N.
    pub fn horizon(&self) -> usize {
        self.n
    }

    /// Whole control periods between a command and its effect (the delay's integer part);
    /// [`Self::solve_delayed`] reads this many commands sent before, plus one.
    pub fn delay_steps(&self) -> usize {
        self.delay_steps
    }

    /// The prediction model.
    pub fn model(&self) -> &LagModel {
        &self.model
    }

    /// The settings the QP was built for.
    pub fn settings(&self) -> &NmpcSettings {
        &self.settings
    }

    /// SQP from the guess `traj`: linearize at `traj`, solve the QP, take the full step, until
    /// no variable moves more than `tolerance` or `max_iterations` QPs (1 = RTI). `traj` holds
    /// the last QP solution on return; on failure it is left at the last good iterate.
    ///
    /// Panics if `reference` does not have N + 1 samples or `traj` is not N + 1 states and N
    /// inputs (a caller bug, not data).
    pub fn solve(
        &mut self,
        x0: &State,
        u_prev: &Input,
        reference: &[RefPoint],
        traj: &mut Trajectory,
        max_iterations: usize,
        tolerance: f64,
    ) -> SqpOutcome {
        let past = std::slice::from_ref(u_prev);
        self.solve_delayed(x0, past, reference, traj, max_iterations, tolerance)
    }

    /// [`Self::solve`] with the commands sent before this step, newest first (`past[0]` is the
    /// previous command, whose rate rows bound `u₀`): under a transport delay the first
    /// intervals are driven by them. Fewer than [`Self::delay_steps`] + 1 of them: the oldest
    /// stands in for the older ones; none: the robot was at rest.
    pub fn solve_delayed(
        &mut self,
        x0: &State,
        past: &[Input],
        reference: &[RefPoint],
        traj: &mut Trajectory,
        max_iterations: usize,
        tolerance: f64,
    ) -> SqpOutcome {
        let u_prev = past.first().copied().unwrap_or([0.0; NU]);
        let n = self.n;
        assert_eq!(reference.len(), n + 1, "reference must have N + 1 samples");
        assert!(
            traj.x.len() == n + 1 && traj.u.len() == n,
            "trajectory must be N + 1 states, N inputs"
        );
        let s = &self.settings;
        // u_prev outside the bounds would make the first rate rows infeasible.
        let u_prev = [
            u_prev[0].clamp(s.v_min_m_s, s.v_max_m_s),
            u_prev[1].clamp(-s.omega_max_rad_s, s.omega_max_rad_s),
        ];
        let (du, n_eq) = ([s.dv_max_m_s(), s.domega_max_rad_s()], NX * (n + 1));
        self.fill_q(&u_prev, reference);
        for j in 0..NU {
            self.b[n_eq + 4 * n + 2 * j] = du[j] + u_prev[j];
            self.b[n_eq + 4 * n + 2 * j + 1] = du[j] - u_prev[j];
        }
        self.b[..NX].copy_from_slice(x0);
        let mut out = SqpOutcome {
            failure: None,
            sqp_iterations: 0,
            qp_iterations: 0,
            last_step_inf: f64::INFINITY,
            converged: false,
        };
        if !self.q.iter().chain(&self.b[..NX]).all(|v| v.is_finite()) {
            out.failure = Some(QpFailure::NonFinite);
            return out;
        }
        if let Err(e) = self.solver.update_q(&self.q) {
            out.failure = Some(update_failure(e));
            return out;
        }
        for _ in 0..max_iterations.max(1) {
            out.sqp_iterations += 1;
            if let Err(f) = self.linearize(traj, past) {
                out.failure = Some(f);
                return out;
            }
            if let Err(e) = self
                .solver
                .update_A(&self.a_nz)
                .and_then(|()| self.solver.update_b(&self.b))
            {
                out.failure = Some(update_failure(e));
                return out;
            }
            self.solver.solve();
            let sol = &self.solver.solution;
            out.qp_iterations += sol.iterations;
            if let Some(f) = QpFailure::from_clarabel(sol.status) {
                out.failure = Some(f);
                return out;
            }
            if !sol.x.iter().all(|v| v.is_finite()) {
                out.failure = Some(QpFailure::NonFinite);
                return out;
            }
            self.z.copy_from_slice(&sol.x);
            let mut step: f64 = 0.0;
            for k in 0..=n {
                for i in 0..NX {
                    step = step.max((self.z[xi(k) + i] - traj.x[k][i]).abs());
                    traj.x[k][i] = self.z[xi(k) + i];
                }
                if k < n {
                    for j in 0..NU {
                        step = step.max((self.z[ui(k) + j] - traj.u[k][j]).abs());
                        traj.u[k][j] = self.z[ui(k) + j];
                    }
                }
            }
            out.last_step_inf = step;
            if step < tolerance {
                out.converged = true;
                break;
            }
        }
        out
    }

    /// `q` from the reference and `u_prev`: each `w (a − r)²` contributes `−2 w r` to `a`'s entry.
    fn fill_q(&mut self, u_prev: &Input, reference: &[RefPoint]) {
        let s = &self.settings;
        let n = self.n;
        self.q.iter_mut().for_each(|v| *v = 0.0);
        for (k, r) in reference.iter().enumerate() {
            let w = if k == n {
                [
                    s.w_terminal_position,
                    s.w_terminal_position,
                    s.w_terminal_heading,
                    s.w_terminal_speed,
                ]
            } else {
                [s.w_position, s.w_position, s.w_heading, s.w_speed]
            };
            let target = [r.x_m, r.y_m, r.theta_rad, r.v_m_s];
            for i in 0..4 {
                self.q[xi(k) + i] = -2.0 * w[i] * target[i];
            }
            if k < n {
                self.q[ui(k)] = -2.0 * s.w_v_cmd * r.v_m_s;
            }
        }
        self.q[ui(0)] -= 2.0 * s.w_dv_cmd * u_prev[0];
        self.q[ui(0) + 1] -= 2.0 * s.w_domega_cmd * u_prev[1];
    }

    /// Writes `[A_k B_k]` and `b`'s dynamics rows for a linearization at `traj` (inputs sent
    /// before this step taken from `past`).
    fn linearize(&mut self, traj: &Trajectory, past: &[Input]) -> Result<(), QpFailure> {
        let s = &self.settings;
        for k in 0..self.n {
            let (new, old) = interval_inputs(k, self.delay_steps);
            let xk = &traj.x[k];
            let (u_new, u_old) = (input_at(&traj.u, past, new), input_at(&traj.u, past, old));
            let (f, jac) = self.model.interval(
                xk,
                &u_new,
                &u_old,
                self.lead_s,
                s.dt_s,
                s.integrator_substeps,
            );
            for r in 0..NX {
                let mut c_r = f[r];
                for c in 0..NZ_INTERVAL {
                    // A constant input's effect is all in F; only variables get a column.
                    let Some(i) = self.jac_slot[k * NX * NZ_INTERVAL + r * NZ_INTERVAL + c] else {
                        continue;
                    };
                    let zc = if c < NX {
                        xk[c]
                    } else if c < NX + NU {
                        u_new[c - NX]
                    } else {
                        u_old[c - NX - NU]
                    };
                    c_r -= jac[r][c] * zc;
                    self.a_nz[i] = -jac[r][c];
                }
                if !c_r.is_finite() {
                    return Err(QpFailure::NonFinite);
                }
                self.b[NX + NX * k + r] = c_r;
            }
        }
        if self.a_nz.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(QpFailure::NonFinite)
        }
    }
}

fn update_failure(_: clarabel::solver::DataUpdateError) -> QpFailure {
    QpFailure::UpdateRejected
}
