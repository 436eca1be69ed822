//! Field-like recordings from the twin, shared by the sysid tests.
use phantom_core::sysid::{CmdSample, OdomSample, Recording};
use phantom_core::twin::{BodyVelocity, Twin, TwinEffect, TwinInput, TwinParams};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

const MS: u64 = 1_000_000;
/// Bag epoch offset (nonzero, as in a real bag).
const T0: u64 = 1_700_000_000_000_000_000;

/// A rich random command sequence (piecewise constant, 0.3–1.5 s holds, stops) driven through
/// a twin with `truth`, recorded as a field robot would.
pub fn record(truth: &TwinParams, duration_s: f64, seed: u64) -> Recording {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).expect("valid");
    let dt = 0.02;
    // Commands on a 0.1 s publishing grid.
    let n_pub = (duration_s / 0.1) as usize;
    let mut cmds = Vec::with_capacity(n_pub);
    let mut hold = 0usize;
    let mut u = TwinInput::default();
    for i in 0..n_pub {
        let t = i as f64 * 0.1;
        if hold == 0 {
            hold = rng.random_range(3..16);
            u = if rng.random::<f64>() < 0.15 {
                TwinInput::default()
            } else {
                TwinInput::new(rng.random_range(-0.4..1.0), rng.random_range(-1.8..1.8))
            };
        }
        hold -= 1;
        let stop = (20.0..26.0).contains(&t);
        let c = if stop { TwinInput::default() } else { u };
        if rng.random::<f64>() < 0.03 {
            continue; // dropped
        }
        cmds.push(CmdSample {
            t_ns: T0 + i as u64 * 100 * MS + rng.random_range(0..2 * MS),
            v_m_s: c.v_m_s,
            omega_rad_s: c.omega_rad_s,
        });
    }
    let mut twin = Twin::new(truth).expect("valid truth");
    let mut odom = vec![];
    let steps = (duration_s / dt) as usize;
    let mut ci = 0;
    for k in 0..steps {
        let t_ns = T0 + k as u64 * 20 * MS;
        while ci + 1 < cmds.len() && cmds[ci + 1].t_ns <= t_ns {
            ci += 1;
        }
        let c = if cmds[ci].t_ns <= t_ns {
            TwinInput::new(cmds[ci].v_m_s, cmds[ci].omega_rad_s)
        } else {
            TwinInput::default()
        };
        let s = twin.step(c, dt);
        let mut b = BodyVelocity {
            vx_m_s: s.v_m_s,
            vy_m_s: 0.0,
            omega_rad_s: s.omega_rad_s,
        };
        for e in twin.effects() {
            b = e.body(b, &s);
        }
        let t_meas = t_ns + 20 * MS;
        let outage = (40_000..40_600).contains(&((t_meas - T0) / MS));
        if outage || rng.random::<f64>() < 0.03 {
            continue;
        }
        let mut nz = |sd: f64| sd * n01.sample(&mut rng);
        odom.push(OdomSample {
            t_ns: (t_meas as i64 + (nz(1.0) * MS as f64) as i64) as u64,
            x_m: s.x_m + nz(0.003),
            y_m: s.y_m + nz(0.003),
            theta_rad: (s.theta_rad + nz(0.003)).sin().atan2((s.theta_rad).cos()),
            v_m_s: b.vx_m_s + nz(0.01),
            vy_m_s: b.vy_m_s + nz(0.01),
            omega_rad_s: b.omega_rad_s + nz(0.02),
        });
    }
    Recording {
        cmd: cmds,
        odom,
        gyro: vec![],
    }
}
