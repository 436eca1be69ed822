//! Demonstrations for the Stage I tests, shared by the unit tests (`#[path]`) and the
//! integration tests: four 6 s episodes of a 10 Hz expert weaving at different yaw rates in the
//! default twin, as `Dataset::push_episode` takes them.
use phantom_core::twin::{Twin, TwinInput, TwinParams, TwinState};

/// One episode: name, odometry `(t_ns, [x, y, yaw, v, ω])`, commands `(t_ns, [v, ω])`.
pub type Episode = (String, Vec<(u64, [f64; 5])>, Vec<(u64, [f64; 2])>);

/// The four episodes.
pub fn episodes() -> Vec<Episode> {
    let mut out = Vec::new();
    for (e, w) in [0.3, -0.3, 0.6, -0.6].into_iter().enumerate() {
        let mut twin = Twin::new(&TwinParams::default()).expect("twin");
        let mut s = TwinState::default();
        let (mut odom, mut cmds) = (Vec::new(), Vec::new());
        let mut cmd = TwinInput::default();
        for k in 0..300u64 {
            let t_ns = k * 20_000_000;
            odom.push((t_ns, [s.x_m, s.y_m, s.theta_rad, s.v_m_s, s.omega_rad_s]));
            if k % 5 == 0 {
                if k >= 5 {
                    cmd = TwinInput::new(0.4, w * (0.5 * k as f64 * 0.02).sin() + 0.1 * w);
                }
                cmds.push((t_ns, [cmd.v_m_s, cmd.omega_rad_s]));
            }
            s = twin.step(cmd, 0.02);
        }
        out.push((format!("weave/{e}"), odom, cmds));
    }
    out
}
