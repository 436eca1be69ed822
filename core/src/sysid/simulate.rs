//! Open-loop simulation of the twin over windows of the grid, and the residuals and errors
//! computed from it.
//!
//! A window `[a, a + n]` starts with an open-loop warm-up: the twin is put in the measured state
//! `warmup_s` before `a` and run with the recorded commands up to `a` (this fills delay lines and
//! settles the velocity states on the model's own response); at `a` its pose is set to the
//! measured pose, then it runs open loop for `n` samples. The predicted measurement is the
//! state's pose and the body velocity `(v_x, v_y, ω_b)` of the effects' body stage.
use crate::twin::{BodyVelocity, Effect, Twin, TwinEffect, TwinState};

use super::data::{Dataset, Split};
use super::settings::SysidSettings;

/// Residual channels: forward speed, yaw rate, lateral speed.
pub const CHANNELS: [&str; 3] = ["v", "w", "vy"];

/// A window of the grid: `start` and `len` further samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First sample (its measurement is the initial pose).
    pub start: usize,
    /// Samples predicted after the start.
    pub len: usize,
}

/// One predicted sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Predicted {
    /// The twin's state.
    pub state: TwinState,
    /// What odometry would measure.
    pub body: BodyVelocity,
}

/// The windows of the fit, validation and horizon sets.
#[derive(Debug, Clone, PartialEq)]
pub struct Windows {
    /// Tiling the fit blocks, skipping stationary windows.
    pub fit: Vec<Window>,
    /// Tiling the validation blocks, stationary ones kept.
    pub validation: Vec<Window>,
    /// Pose-error starts in validation blocks (length = horizon).
    pub horizon: Vec<Window>,
    /// Pose-error starts in fit blocks where something moves, spaced as [`Self::horizon`]:
    /// the multi-step output error on the fitted data, for comparing fitted chains.
    pub fit_horizon: Vec<Window>,
    /// Warm-up length, samples.
    pub warmup: usize,
}

impl Windows {
    /// Cuts `ds` into windows.
    pub fn new(ds: &Dataset, s: &SysidSettings) -> Self {
        let n_win = ((s.fit_window_s / ds.sample_dt_s).round() as usize).max(2);
        let n_hor = ((s.horizon_s / ds.sample_dt_s).round() as usize).max(1);
        let spacing = ((s.start_spacing_s / ds.sample_dt_s).round() as usize).max(1);
        let mut w = Windows {
            fit: vec![],
            validation: vec![],
            horizon: vec![],
            fit_horizon: vec![],
            warmup: (s.warmup_s / ds.sample_dt_s).round() as usize,
        };
        // Tile greedily: a window that does not fit (gap, block edge) moves the start on by one.
        let mut k = 0;
        while k + n_win < ds.len() {
            if ds.contiguous(k, k + n_win) {
                let win = Window {
                    start: k,
                    len: n_win,
                };
                match ds.split[k] {
                    Split::Fit if (k..=k + n_win).any(|i| ds.moving[i]) => w.fit.push(win),
                    Split::Fit => {}
                    Split::Validation => w.validation.push(win),
                }
                k += n_win;
            } else {
                k += 1;
            }
        }
        w.horizon = horizon_starts(ds, n_hor, spacing, |k| ds.split[k] == Split::Validation);
        w.fit_horizon = horizon_starts(ds, n_hor, spacing, |k| {
            ds.split[k] == Split::Fit && (k..=k + n_hor).any(|i| ds.moving[i])
        });
        w
    }
}

fn body_of(effects: &[Effect], s: &TwinState) -> BodyVelocity {
    let mut b = BodyVelocity {
        vx_m_s: s.v_m_s,
        vy_m_s: 0.0,
        omega_rad_s: s.omega_rad_s,
    };
    for e in effects {
        b = e.body(b, s);
    }
    b
}

/// Simulates `win` with the effect chain `effects` (cloned, so internal state starts empty;
/// a clock at the window's time in its recording);
/// returns `len + 1` predictions, the first being the start.
pub fn simulate(ds: &Dataset, effects: &[Effect], win: Window, warmup: usize) -> Vec<Predicted> {
    let w = ds.warmup_before(win.start, warmup);
    let mut effects = effects.to_vec();
    // Terms that read the clock see the time into the recording where the warm-up starts.
    for e in &mut effects {
        if let Effect::ResidualTerms(r) = e {
            r.start_clock_at(ds.t_s[win.start - w]);
        }
    }
    let mut twin = Twin::from_effects(effects);
    let h = ds.sim_dt_s;
    let ns = ds.substeps;
    twin.set_state(ds.meas[win.start - w].state());
    for k in win.start - w..win.start {
        for j in 0..ns {
            twin.step(ds.cmd[k * ns + j], h);
        }
    }
    let m0 = ds.meas[win.start];
    let s = *twin.state();
    twin.set_state(TwinState {
        x_m: m0.x_m,
        y_m: m0.y_m,
        theta_rad: m0.theta_rad,
        ..if w == 0 { m0.state() } else { s }
    });
    let mut out = Vec::with_capacity(win.len + 1);
    out.push(Predicted {
        state: *twin.state(),
        body: body_of(twin.effects(), twin.state()),
    });
    for k in win.start..win.start + win.len {
        for j in 0..ns {
            twin.step(ds.cmd[k * ns + j], h);
        }
        out.push(Predicted {
            state: *twin.state(),
            body: body_of(twin.effects(), twin.state()),
        });
    }
    out
}

/// Per-channel residuals `y_meas − y_twin` of each window (samples after the start), as
/// `[channel][window][sample]`.
pub fn residuals(
    ds: &Dataset,
    effects: &[Effect],
    windows: &[Window],
    warmup: usize,
) -> [Vec<Vec<f64>>; 3] {
    let mut r: [Vec<Vec<f64>>; 3] = Default::default();
    for &win in windows {
        let p = simulate(ds, effects, win, warmup);
        let mut seg: [Vec<f64>; 3] = Default::default();
        for (i, pi) in p.iter().enumerate().skip(1) {
            let m = &ds.meas[win.start + i];
            seg[0].push(m.v_m_s - pi.body.vx_m_s);
            seg[1].push(m.omega_rad_s - pi.body.omega_rad_s);
            seg[2].push(m.vy_m_s - pi.body.vy_m_s);
        }
        for (c, s) in seg.into_iter().enumerate() {
            r[c].push(s);
        }
    }
    r
}

/// Mean position error at the end of each horizon window, m, and the errors themselves.
pub fn pose_errors(
    ds: &Dataset,
    effects: &[Effect],
    windows: &[Window],
    warmup: usize,
) -> Vec<f64> {
    windows
        .iter()
        .map(|&win| {
            let p = simulate(ds, effects, win, warmup);
            let end = p[p.len() - 1].state;
            let m = &ds.meas[win.start + win.len];
            (end.x_m - m.x_m).hypot(end.y_m - m.y_m)
        })
        .collect()
}

/// Windows of `n_hor` contiguous samples whose start `keep` accepts, `spacing` apart after
/// each one taken (the pose error's starts).
fn horizon_starts(
    ds: &Dataset,
    n_hor: usize,
    spacing: usize,
    keep: impl Fn(usize) -> bool,
) -> Vec<Window> {
    let mut out = Vec::new();
    let mut k = 0;
    while k + n_hor < ds.len() {
        if keep(k) && ds.contiguous(k, k + n_hor) {
            out.push(Window {
                start: k,
                len: n_hor,
            });
            k += spacing;
        } else {
            k += 1;
        }
    }
    out
}
