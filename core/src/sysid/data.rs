//! Measured data: raw command and odometry streams, aligned onto one fixed-rate grid.
//!
//! Commands: zero-order hold on receive time (`t_ns` = the bag's log time), a command older
//! than `cmd_timeout_s` is zero. Odometry: linear interpolation on its own stamp between the
//! two messages around a grid time (heading interpolated along the short way and unwrapped
//! along the grid); a grid sample whose neighbours are more than `max_gap_s` apart is invalid
//! (dropped messages), as is one outside the odometry's span. Unsorted, duplicated or
//! non-finite messages are dropped first (timestamp jitter reorders them at worst).
use crate::twin::{TwinInput, TwinState};

use super::error::SysidError;
use super::settings::SysidSettings;

/// One velocity command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmdSample {
    /// Receive time, ns.
    pub t_ns: u64,
    /// Forward speed command, m/s.
    pub v_m_s: f64,
    /// Yaw-rate command, rad/s.
    pub omega_rad_s: f64,
}

/// One odometry message (pose in the odom frame, twist in the body frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomSample {
    /// Measurement time (header stamp), ns.
    pub t_ns: u64,
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Yaw, rad.
    pub theta_rad: f64,
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Lateral speed, m/s.
    pub vy_m_s: f64,
    /// Yaw rate, rad/s.
    pub omega_rad_s: f64,
}

/// One gyro reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// Measurement time, ns.
    pub t_ns: u64,
    /// Yaw rate (z), rad/s.
    pub omega_rad_s: f64,
}

/// The raw streams of one recording (one bag).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// Velocity commands.
    pub cmd: Vec<CmdSample>,
    /// Odometry.
    pub odom: Vec<OdomSample>,
    /// IMU gyro, may be empty.
    pub gyro: Vec<GyroSample>,
}

/// A measured sample on the grid.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measured {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad, unwrapped along the recording.
    pub theta_rad: f64,
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Lateral speed, m/s.
    pub vy_m_s: f64,
    /// Yaw rate, rad/s.
    pub omega_rad_s: f64,
}

impl Measured {
    /// As a twin state.
    pub fn state(&self) -> TwinState {
        TwinState {
            x_m: self.x_m,
            y_m: self.y_m,
            theta_rad: self.theta_rad,
            v_m_s: self.v_m_s,
            omega_rad_s: self.omega_rad_s,
        }
    }
}

/// Which part a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Fitted.
    Fit,
    /// Only evaluated.
    Validation,
}

/// All recordings on one grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Grid step, s.
    pub sample_dt_s: f64,
    /// Twin steps per grid step.
    pub substeps: usize,
    /// Twin step, s (`sample_dt_s / substeps`).
    pub sim_dt_s: f64,
    /// Time since its recording's first grid sample, s.
    pub t_s: Vec<f64>,
    /// Measurement at each sample (meaningful where `valid`).
    pub meas: Vec<Measured>,
    /// Odometry available around the sample.
    pub valid: Vec<bool>,
    /// Command at each twin substep: `cmd[k * substeps + j]` over `[t_k + j·h, t_k + (j+1)·h)`.
    pub cmd: Vec<TwinInput>,
    /// Recording index of each sample (windows never cross recordings).
    pub recording: Vec<usize>,
    /// Fit or validation.
    pub split: Vec<Split>,
    /// Something is commanded or moving.
    pub moving: Vec<bool>,
    /// Whether ω came from a gyro, per recording.
    pub gyro_used: Vec<bool>,
}

fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor()
}

fn clean<T: Copy>(mut v: Vec<T>, t: impl Fn(&T) -> u64, ok: impl Fn(&T) -> bool) -> Vec<T> {
    v.retain(|s| ok(s));
    v.sort_by_key(|s| t(s));
    v.dedup_by_key(|s| t(s));
    v
}

/// Index `i` with `ts[i] <= t < ts[i+1]`, from a hint that only moves forward.
fn bracket(ts: &[u64], t: u64, hint: &mut usize) -> Option<usize> {
    while *hint + 1 < ts.len() && ts[*hint + 1] <= t {
        *hint += 1;
    }
    (ts.len() >= 2 && ts[*hint] <= t && *hint + 1 < ts.len()).then_some(*hint)
}

impl Dataset {
    /// Aligns and resamples `recordings` with the twin step `twin_dt_s`.
    pub fn build(
        recordings: &[Recording],
        twin_dt_s: f64,
        s: &SysidSettings,
    ) -> Result<Self, SysidError> {
        s.validate()?;
        let sample_dt_s = 1.0 / s.sample_rate_hz;
        let substeps = ((sample_dt_s / twin_dt_s).round() as usize).max(1);
        let mut ds = Dataset {
            sample_dt_s,
            substeps,
            sim_dt_s: sample_dt_s / substeps as f64,
            t_s: vec![],
            meas: vec![],
            valid: vec![],
            cmd: vec![],
            recording: vec![],
            split: vec![],
            moving: vec![],
            gyro_used: vec![],
        };
        let dt_ns = (sample_dt_s * 1e9).round() as u64;
        let sub_ns = dt_ns / substeps as u64;
        for (ri, rec) in recordings.iter().enumerate() {
            let cmd = clean(
                rec.cmd.clone(),
                |c| c.t_ns,
                |c| c.v_m_s.is_finite() && c.omega_rad_s.is_finite(),
            );
            let odom = clean(
                rec.odom.clone(),
                |o| o.t_ns,
                |o| {
                    [o.x_m, o.y_m, o.theta_rad, o.v_m_s, o.vy_m_s, o.omega_rad_s]
                        .iter()
                        .all(|x| x.is_finite())
                },
            );
            let gyro = clean(rec.gyro.clone(), |g| g.t_ns, |g| g.omega_rad_s.is_finite());
            let use_gyro = s.use_gyro && gyro.len() >= 2;
            if cmd.is_empty() || odom.len() < 2 {
                return Err(SysidError::NotEnoughData {
                    recording: ri,
                    what: format!(
                        "{} commands and {} odometry messages (need >= 1 and >= 2)",
                        cmd.len(),
                        odom.len()
                    ),
                });
            }
            ds.gyro_used.push(use_gyro);
            let start = cmd[0].t_ns.max(odom[0].t_ns);
            let start = start.div_ceil(dt_ns) * dt_ns;
            let end = odom[odom.len() - 1].t_ns;
            let ots: Vec<u64> = odom.iter().map(|o| o.t_ns).collect();
            let gts: Vec<u64> = gyro.iter().map(|g| g.t_ns).collect();
            let cts: Vec<u64> = cmd.iter().map(|c| c.t_ns).collect();
            let (mut oh, mut gh, mut ch) = (0usize, 0usize, 0usize);
            let max_gap_ns = (s.max_gap_s * 1e9) as u64;
            let timeout_ns = (s.cmd_timeout_s * 1e9) as u64;
            let block_ns = (s.block_s * 1e9) as u64;
            let mut prev_theta: Option<f64> = None;
            let mut t = start;
            while t <= end {
                let mut m = Measured::default();
                let mut valid = false;
                if let Some(i) = bracket(&ots, t, &mut oh) {
                    let (a, b) = (&odom[i], &odom[i + 1]);
                    if b.t_ns - a.t_ns <= max_gap_ns {
                        let f = (t - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
                        let lerp = |x: f64, y: f64| x + f * (y - x);
                        let th = a.theta_rad + f * wrap(b.theta_rad - a.theta_rad);
                        let th = match prev_theta {
                            Some(p) => p + wrap(th - p),
                            None => th,
                        };
                        prev_theta = Some(th);
                        m = Measured {
                            x_m: lerp(a.x_m, b.x_m),
                            y_m: lerp(a.y_m, b.y_m),
                            theta_rad: th,
                            v_m_s: lerp(a.v_m_s, b.v_m_s),
                            vy_m_s: lerp(a.vy_m_s, b.vy_m_s),
                            omega_rad_s: lerp(a.omega_rad_s, b.omega_rad_s),
                        };
                        valid = true;
                    }
                }
                if valid && use_gyro {
                    match bracket(&gts, t, &mut gh) {
                        Some(i) if gyro[i + 1].t_ns - gyro[i].t_ns <= max_gap_ns => {
                            let (a, b) = (&gyro[i], &gyro[i + 1]);
                            let f = (t - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
                            m.omega_rad_s = a.omega_rad_s + f * (b.omega_rad_s - a.omega_rad_s);
                        }
                        _ => valid = false,
                    }
                }
                let mut moving = valid
                    && (m.v_m_s.abs() > s.stationary_v_m_s
                        || m.omega_rad_s.abs() > s.stationary_omega_rad_s);
                for j in 0..substeps {
                    let ts = t + j as u64 * sub_ns;
                    while ch + 1 < cts.len() && cts[ch + 1] <= ts {
                        ch += 1;
                    }
                    let c = &cmd[ch];
                    let u = if c.t_ns <= ts && ts - c.t_ns <= timeout_ns {
                        TwinInput::new(c.v_m_s, c.omega_rad_s)
                    } else {
                        TwinInput::default()
                    };
                    moving |= u.v_m_s.abs() > s.stationary_v_m_s
                        || u.omega_rad_s.abs() > s.stationary_omega_rad_s;
                    ds.cmd.push(u);
                }
                let block = ((t - start) / block_ns) as usize;
                ds.split
                    .push(if block % s.validation_every == s.validation_every - 1 {
                        Split::Validation
                    } else {
                        Split::Fit
                    });
                ds.t_s.push((t - start) as f64 * 1e-9);
                ds.meas.push(m);
                ds.valid.push(valid);
                ds.recording.push(ri);
                ds.moving.push(moving);
                t += dt_ns;
            }
        }
        Ok(ds)
    }

    /// Number of grid samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Whether samples `a..=b` are all valid, in one recording and one split.
    pub fn contiguous(&self, a: usize, b: usize) -> bool {
        b < self.len()
            && (a..=b).all(|k| {
                self.valid[k]
                    && self.recording[k] == self.recording[a]
                    && self.split[k] == self.split[a]
            })
    }

    /// How many samples before `k` can serve as open-loop warm-up (valid, same recording), at
    /// most `max`.
    pub fn warmup_before(&self, k: usize, max: usize) -> usize {
        let mut n = 0;
        while n < max
            && n < k
            && self.valid[k - n - 1]
            && self.recording[k - n - 1] == self.recording[k]
        {
            n += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(t_ns: u64, x: f64, th: f64) -> OdomSample {
        OdomSample {
            t_ns,
            x_m: x,
            y_m: 0.0,
            theta_rad: th,
            v_m_s: 1.0,
            vy_m_s: 0.0,
            omega_rad_s: 0.0,
        }
    }

    #[test]
    fn holds_commands_interpolates_odometry_and_marks_gaps() {
        let ms = 1_000_000u64;
        let mut rec = Recording::default();
        rec.cmd.push(CmdSample {
            t_ns: 0,
            v_m_s: 1.0,
            omega_rad_s: 0.0,
        });
        rec.cmd.push(CmdSample {
            t_ns: 50 * ms,
            v_m_s: 2.0,
            omega_rad_s: 0.0,
        });
        // Heading crosses ±π; one gap of 225 ms; a duplicate and a NaN message.
        for i in 0..20u64 {
            if (8..16).contains(&i) {
                continue;
            }
            let th = 3.1 + 0.02 * i as f64;
            rec.odom.push(odom(i * 25 * ms, i as f64, wrap(th)));
        }
        rec.odom.push(odom(0, 0.0, 3.1));
        rec.odom.push(OdomSample {
            x_m: f64::NAN,
            ..odom(1, 0.0, 0.0)
        });
        let s = SysidSettings {
            sample_rate_hz: 25.0,
            ..SysidSettings::default()
        };
        let ds = Dataset::build(&[rec], 0.02, &s).expect("builds");
        assert_eq!(ds.substeps, 2);
        // Grid 0, 40, 80 ms...: sample 1 at 40 ms is odometry 1.6.
        assert!((ds.meas[1].x_m - 1.6).abs() < 1e-9);
        // Command held: substeps at 0, 20 | 40, 60 ms → 1, 1 | 1, 2.
        assert_eq!(ds.cmd[2].v_m_s, 1.0);
        assert_eq!(ds.cmd[3].v_m_s, 2.0);
        // Unwrapped heading keeps increasing through π.
        assert!((0..4).all(|k| ds.meas[k + 1].theta_rad > ds.meas[k].theta_rad));
        assert!(ds.meas[4].theta_rad > std::f64::consts::PI);
        // The 175..400 ms gap is invalid.
        assert!(!ds.valid[5] && !ds.valid[9]);
        assert!(ds.valid[4] && ds.valid[10]);
    }
}
