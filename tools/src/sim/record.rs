//! Writes twin episodes to a bag in the demonstration format
//! ([`phantom::demo_format`], the one the `nmpc_expert` node records).
use phantom::demo_format::{reference_msg, topics};
use phantom_bag::{BagError, BagWriter};
use phantom_msgs::{StringMsg, Twist};
use phantom_pipelines::sensors;

use super::episode::{Episode, EpisodeEnd, ExpertSpec};

pub use phantom::demo_format::add_topics;

/// Writes episode `index` starting at bag time `t0_ns`; returns the time after its last sample.
pub fn write_episode(
    w: &mut BagWriter,
    spec: &ExpertSpec,
    seed: u64,
    index: usize,
    ep: &Episode,
    t0_ns: u64,
) -> Result<u64, BagError> {
    let info = serde_json::json!({
        "expert": spec.kind(),
        "config": spec.config(),
        "seed": seed,
        "episode": index,
        "end": match ep.end { EpisodeEnd::Done => "done", EpisodeEnd::TimedOut => "timed_out" },
        "samples": ep.samples.len(),
    });
    w.write(
        topics::EPISODE,
        &StringMsg {
            data: info.to_string(),
        },
        t0_ns,
        t0_ns,
    )?;
    let path = reference_msg(&ep.reference, t0_ns);
    w.write(topics::REFERENCE, &path, t0_ns, t0_ns)?;
    let mut end = t0_ns;
    for s in &ep.samples {
        let t = t0_ns + s.t_ns;
        let odom = sensors::odometry(&s.state, t);
        w.write(topics::ODOM, &odom, t, t)?;
        let imu = sensors::imu(&s.state, t);
        w.write(topics::IMU, &imu, t, t)?;
        if s.new_cmd {
            // The command was issued at the start of this step.
            let t_cmd = t.saturating_sub(20_000_000);
            let twist = Twist::planar(s.cmd.v_m_s, s.cmd.omega_rad_s);
            w.write(topics::CMD_VEL, &twist, t_cmd, t_cmd)?;
        }
        end = t;
    }
    Ok(end)
}
