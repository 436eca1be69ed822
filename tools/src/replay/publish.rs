//! `phantom replay BAG --publish`: the bag back on ROS 2, paced by its log times, with
//! `/clock`, like `ros2 bag play --clock`, so live nodes with `use_sim_time` run on bag time.
//!
//! Each topic of a supported type is republished with the reliability it was recorded with
//! (`offered_qos_profiles`); topics of other types are skipped and named once. Large messages
//! (a 520 KB Livox cloud) leave RustDDS as back-to-back MTU fragments with no pacing, which a
//! Fast DDS subscriber (rclpy, RViz) drops unless its receive socket buffer holds a whole
//! burst: give the subscriber `deploy/fastdds/large_messages.xml`
//! (`FASTRTPS_DEFAULT_PROFILES_FILE`), and `net.core.rmem_max` ≥ 4 MiB
//! (`deploy/sysctl/60-phantom-dds.conf`). `tools/tests/dds_replay_publish.rs` measures both.
use std::collections::BTreeMap;
use std::path::Path as FsPath;
use std::sync::atomic::Ordering;
use std::time::{Duration as StdDuration, Instant};

use anyhow::{anyhow, Context as _, Result};
use phantom_bag::{BagMessage, BagReader, Filter};
use phantom_msgs::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use phantom_msgs::{for_each_message_type, RosMessage};
use ros2_client::ros2::LogLevel;

use phantom::dds::{reliable_qos, sensor_qos, RosNode};
use phantom::node_common::shutdown_flag;
use phantom::ros_args::RosArgs;

/// Playback settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PublishSettings {
    /// Playback rate (1 = real time).
    pub rate: f64,
    /// Start over at the end until interrupted.
    pub looped: bool,
}

type Republish = Box<dyn Fn(&BagMessage) -> Result<()>>;

fn republisher(
    ros: &mut RosNode,
    topic: &str,
    type_name: &str,
    best_effort: bool,
) -> Result<Option<Republish>> {
    let qos = if best_effort {
        sensor_qos()
    } else {
        reliable_qos(10)
    };
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::TYPE_NAME {
                let publisher = ros.publisher::<$t>(topic, &qos)?;
                let name = topic.to_owned();
                return Ok(Some(Box::new(move |m: &BagMessage| {
                    let msg = m.decode::<$t>()?;
                    publisher
                        .publish(msg)
                        .map_err(|e| anyhow!("publishing {name}: {e:?}"))
                })));
            }
        };
    }
    for_each_message_type!(try_type);
    Ok(None)
}

/// Plays `bag` on ROS 2 until its end (or forever with `looped`), or SIGINT.
pub fn run(bag: &FsPath, s: &PublishSettings, ros_argv: Vec<String>) -> Result<()> {
    if !(s.rate.is_finite() && s.rate > 0.0) {
        return Err(anyhow!("--rate {} must be a positive number", s.rate));
    }
    let mut argv = vec!["--ros-args".to_owned()];
    argv.extend(ros_argv);
    let args = RosArgs::parse(argv)?;
    let mut ros = RosNode::start("phantom_player", &args)?;
    let reader = BagReader::open(bag).with_context(|| format!("opening {}", bag.display()))?;
    let clock = ros.publisher::<Clock>("/clock", &reliable_qos(10))?;
    let mut publishers: BTreeMap<String, Republish> = BTreeMap::new();
    for c in reader.channels() {
        let yaml = c
            .metadata
            .get("offered_qos_profiles")
            .map(String::as_str)
            .unwrap_or("");
        let best_effort = phantom_bag::qos::first_value(yaml, "reliability")
            .is_some_and(|r| r == "best_effort" || r == "2");
        let name = args.remap(&c.topic);
        match republisher(&mut ros, &name, &c.type_name, best_effort)? {
            Some(p) => {
                publishers.insert(c.topic.clone(), p);
            }
            None => ros.log(
                LogLevel::Warn,
                &format!(
                    "{}: type {} is not republished (not supported)",
                    c.topic, c.type_name
                ),
            ),
        }
    }
    let term = shutdown_flag()?;
    ros.log(
        LogLevel::Info,
        &format!(
            "playing {} ({} topics) at {}×, domain {}",
            bag.display(),
            publishers.len(),
            s.rate,
            ros.domain_id
        ),
    );
    // Let subscribers match before the first message (as ros2 bag play's --delay would).
    std::thread::sleep(StdDuration::from_millis(1500));
    let mut played = 0u64;
    loop {
        let start = Instant::now();
        let mut first: Option<u64> = None;
        let mut last_clock: Option<u64> = None;
        for m in reader.messages_tolerant(Filter::default())? {
            if term.load(Ordering::Relaxed) {
                return Ok(());
            }
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    ros.log(LogLevel::Error, &format!("stopping at damage: {e}"));
                    break;
                }
            };
            let t0 = *first.get_or_insert(m.log_time);
            let due =
                StdDuration::from_secs_f64(m.log_time.saturating_sub(t0) as f64 * 1e-9 / s.rate);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
            // /clock at least every 10 ms of bag time, before the message it precedes.
            if last_clock.is_none_or(|c| m.log_time >= c + 10_000_000) {
                let _ = clock.publish(Clock {
                    clock: Time::from_nanos(m.log_time),
                });
                last_clock = Some(m.log_time);
            }
            if let Some(p) = publishers.get(m.topic()) {
                if let Err(e) = p(&m) {
                    ros.log(LogLevel::Error, &phantom::error_text::anyhow_chain(&e));
                }
                played += 1;
            }
        }
        if !s.looped || term.load(Ordering::Relaxed) {
            break;
        }
    }
    ros.log(LogLevel::Info, &format!("played {played} messages"));
    Ok(())
}
