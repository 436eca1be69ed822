//! Writes episodes to a bag in the demonstration format (see the module docs of `sim`).
use phantom_bag::{BagError, BagWriter, QosProfile};
use phantom_msgs::{
    Header, Imu, Odometry, Path, Point, Pose, PoseStamped, Quaternion, StringMsg, Time, Twist,
};

use super::episode::{Episode, EpisodeEnd, ExpertSpec};

/// Topic names of a demonstration bag.
pub mod topics {
    /// The reference the expert follows.
    pub const REFERENCE: &str = "/phantom/reference";
    /// Odometry (odom → base_link).
    pub const ODOM: &str = "/dlio/odom_node/odom";
    /// IMU (orientation and gyro from the twin).
    pub const IMU: &str = "/bno055/imu";
    /// The expert's command.
    pub const CMD_VEL: &str = "/cmd_vel";
    /// One JSON object per episode: expert, config, seed, episode, end.
    pub const EPISODE: &str = "/phantom/episode";
}

fn header(t_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: frame.to_owned(),
    }
}

/// The reference as a nav_msgs/Path in `odom`.
pub fn reference_msg(points: &[[f64; 2]], t_ns: u64) -> Path {
    Path {
        header: header(t_ns, "odom"),
        poses: points
            .iter()
            .map(|p| PoseStamped {
                header: header(t_ns, "odom"),
                pose: Pose {
                    position: Point {
                        x: p[0],
                        y: p[1],
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            })
            .collect(),
    }
}

/// Adds the demonstration topics with the QoS the field recorder offers.
pub fn add_topics(w: &mut BagWriter) -> Result<(), BagError> {
    w.add_topic::<Path>(topics::REFERENCE, &[QosProfile::reliable()])?;
    w.add_topic::<Odometry>(topics::ODOM, &[QosProfile::sensor_data()])?;
    w.add_topic::<Imu>(topics::IMU, &[QosProfile::sensor_data()])?;
    w.add_topic::<Twist>(topics::CMD_VEL, &[QosProfile::reliable()])?;
    w.add_topic::<StringMsg>(topics::EPISODE, &[QosProfile::reliable()])?;
    Ok(())
}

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
        let odom = super::sensors::odometry(&s.state, t);
        w.write(topics::ODOM, &odom, t, t)?;
        let imu = super::sensors::imu(&s.state, t);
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
