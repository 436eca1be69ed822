//! The Stage I dataset: expert demonstrations read from MCAP bags with `phantom_bag`, the same
//! reader and topics as a field bag from `nmpc_expert` (so a real bag trains the same way).
//!
//! Topics: `/phantom/episode` (String JSON, starts an episode; optional — a bag without it is
//! one episode), `/dlio/odom_node/odom` (pose + body twist), `/cmd_vel` (the expert's action).
//! One sample per expert command at time t, from the first non-zero command of its episode on:
//!
//! - proprioceptive state s^P: the previous [`PAST_ACTIONS`] commands (v, ω) (zero before the
//!   episode's start) and the body velocity (v, ω) of the latest odometry at or before t;
//! - future reference s^F: the expert's own future trajectory, the odometry positions at
//!   t + [`FUTURE_HORIZONS_S`], in the robot frame at t (x forward, y left, m); past the
//!   episode's end the last pose is repeated;
//! - target a*: the command (v [m/s], ω [rad/s]).
//!
//! Encoder input x = [a_{t−1}, …, a_{t−K}, v, ω, p_1, …, p_M] ([`INPUT_DIM`] floats).
//!
//! Each episode is also kept whole ([`ExpertEpisode`]: poses at the odometry rate, commands at
//! the expert's control rate) for Stage I in the twin, which builds the same input from the
//! agent's own state ([`crate::stage1::twin`]).
use std::path::Path;

use phantom_bag::{BagReader, Filter};
use phantom_msgs::{Odometry, StringMsg, Twist};

/// Past commands in the proprioceptive state.
pub const PAST_ACTIONS: usize = 3;
/// Future reference horizons, s.
pub const FUTURE_HORIZONS_S: [f64; 4] = [0.25, 0.5, 0.75, 1.0];
/// Encoder input width: 2 K + 2 + 2 M.
pub const INPUT_DIM: usize = 2 * PAST_ACTIONS + 2 + 2 * FUTURE_HORIZONS_S.len();

/// Topic names of a demonstration bag.
pub const EPISODE_TOPIC: &str = "/phantom/episode";
/// Odometry topic.
pub const ODOM_TOPIC: &str = "/dlio/odom_node/odom";
/// Expert command topic.
pub const CMD_TOPIC: &str = "/cmd_vel";

/// Demonstration samples.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    /// `[n, INPUT_DIM]` row-major encoder inputs.
    pub inputs: Vec<f32>,
    /// `[n, 2]` expert actions (v, ω), physical units.
    pub actions: Vec<f32>,
    /// `[n, 2]` the previous expert action (the conditioned decoder's a_{t−1}), physical units.
    pub prev_actions: Vec<f32>,
    /// Expert kind per sample (`nmpc/<config>` or `row_change`), for the card.
    pub experts: Vec<String>,
    /// Episodes read.
    pub episodes: usize,
    /// Per sample, the index of its episode in [`Dataset::expert_episodes`].
    pub sample_episode: Vec<usize>,
    /// The episodes themselves (poses and commands), for Stage I in the twin.
    pub expert_episodes: Vec<ExpertEpisode>,
}

/// One demonstration episode as the twin rollout replays it: the expert's poses at the
/// odometry rate and its commands (the frames) at its own control rate.
#[derive(Debug, Clone, Default)]
pub struct ExpertEpisode {
    /// Expert kind (`nmpc/<config>` or `row_change`).
    pub name: String,
    /// Odometry stamps, ns, ascending.
    pub odom_t_ns: Vec<u64>,
    /// Odometry poses (x, y, yaw) [m, m, rad] at those stamps.
    pub poses: Vec<[f64; 3]>,
    /// The expert's commands from the first non-zero one on: stamp (ns) and a* = (v, ω). Each
    /// is held until the next one, so the gap to the next stamp is the control period.
    pub frames: Vec<(u64, [f64; 2])>,
}

impl ExpertEpisode {
    /// Index of the latest odometry at or before `t_ns` (the first one before any).
    pub fn odom_index(&self, t_ns: u64) -> usize {
        self.odom_t_ns
            .partition_point(|t| *t <= t_ns)
            .saturating_sub(1)
    }

    /// The expert's pose at `t_ns` (the latest odometry at or before it).
    pub fn pose_at(&self, t_ns: u64) -> [f64; 3] {
        self.poses[self.odom_index(t_ns)]
    }

    /// Whether the full future reference (all of [`FUTURE_HORIZONS_S`]) exists at `t_ns`.
    pub fn has_future(&self, t_ns: u64) -> bool {
        let last = self.odom_t_ns.last().copied().unwrap_or(0);
        t_ns + (FUTURE_HORIZONS_S[FUTURE_HORIZONS_S.len() - 1] * 1e9) as u64 <= last
    }
}

impl Dataset {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.actions.len() / 2
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Adds one episode from memory, as [`load`] does from a bag: odometry `(t_ns, [x, y, yaw,
    /// v, ω])` and expert commands `(t_ns, [v, ω])`, both ascending in time.
    pub fn push_episode(
        &mut self,
        name: &str,
        odom: Vec<(u64, [f64; 5])>,
        cmds: Vec<(u64, [f64; 2])>,
    ) {
        add_episode(
            self,
            Episode {
                name: name.to_string(),
                odom,
                cmds,
            },
        );
    }
}

#[derive(Default)]
struct Episode {
    name: String,
    odom: Vec<(u64, [f64; 5])>, // t, (x, y, yaw, v, ω)
    cmds: Vec<(u64, [f64; 2])>,
}

fn yaw(q: &phantom_msgs::Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

fn episode_name(json: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(json).unwrap_or_default();
    let expert = v
        .get("expert")
        .and_then(|e| e.as_str())
        .unwrap_or("unknown");
    match v.get("config").and_then(|c| c.as_str()) {
        Some(c) if !c.is_empty() && expert == "nmpc" => format!("nmpc/{c}"),
        _ => expert.to_string(),
    }
}

/// Reads every bag in `paths` into one dataset.
pub fn load(paths: &[impl AsRef<Path>]) -> Result<Dataset, phantom_bag::BagError> {
    let mut ds = Dataset::default();
    for p in paths {
        let reader = BagReader::open(p)?;
        let filter = Filter::topics([EPISODE_TOPIC, ODOM_TOPIC, CMD_TOPIC]);
        let mut ep = Episode {
            name: "field".into(),
            ..Default::default()
        };
        for m in reader.messages(filter)? {
            let m = m?;
            match m.topic() {
                EPISODE_TOPIC => {
                    let name = episode_name(&m.decode::<StringMsg>()?.data);
                    add_episode(&mut ds, std::mem::take(&mut ep));
                    ep.name = name;
                }
                ODOM_TOPIC => {
                    let o = m.decode::<Odometry>()?;
                    let p = &o.pose.pose;
                    let t = &o.twist.twist;
                    ep.odom.push((
                        m.log_time,
                        [
                            p.position.x,
                            p.position.y,
                            yaw(&p.orientation),
                            t.linear.x,
                            t.angular.z,
                        ],
                    ));
                }
                _ => {
                    let c = m.decode::<Twist>()?;
                    ep.cmds.push((m.log_time, [c.linear.x, c.angular.z]));
                }
            }
        }
        add_episode(&mut ds, ep);
    }
    Ok(ds)
}

fn add_episode(ds: &mut Dataset, ep: Episode) {
    if ep.odom.is_empty() || ep.cmds.is_empty() {
        return;
    }
    let Some(first) = ep.cmds.iter().position(|(_, a)| a[0] != 0.0 || a[1] != 0.0) else {
        return;
    };
    ds.episodes += 1;
    ds.expert_episodes.push(ExpertEpisode {
        name: ep.name.clone(),
        odom_t_ns: ep.odom.iter().map(|(t, _)| *t).collect(),
        poses: ep.odom.iter().map(|(_, s)| [s[0], s[1], s[2]]).collect(),
        frames: ep.cmds[first..].to_vec(),
    });
    let episode = ds.expert_episodes.len() - 1;
    let state_at = |t: u64| {
        let k = ep.odom.partition_point(|(to, _)| *to <= t);
        ep.odom[k.saturating_sub(1)].1
    };
    for j in first..ep.cmds.len() {
        let (t, a) = ep.cmds[j];
        let s = state_at(t);
        for k in 1..=PAST_ACTIONS {
            let prev = if j >= k { ep.cmds[j - k].1 } else { [0.0; 2] };
            ds.inputs.extend(prev.map(|v| v as f32));
        }
        ds.inputs.extend([s[3] as f32, s[4] as f32]);
        let (sin, cos) = s[2].sin_cos();
        for h in FUTURE_HORIZONS_S {
            let f = state_at(t + (h * 1e9) as u64);
            let (dx, dy) = (f[0] - s[0], f[1] - s[1]);
            ds.inputs
                .extend([(cos * dx + sin * dy) as f32, (-sin * dx + cos * dy) as f32]);
        }
        ds.actions.extend(a.map(|v| v as f32));
        let prev = if j > 0 { ep.cmds[j - 1].1 } else { [0.0; 2] };
        ds.prev_actions.extend(prev.map(|v| v as f32));
        ds.experts.push(ep.name.clone());
        ds.sample_episode.push(episode);
    }
}
