//! The one node loop: every node executable is its configuration and [`serve`] of a
//! [`Served`] node (its pipeline and what it publishes).
//!
//! The loop owns what every node does the same way: the DDS participant with the node's
//! parameters on the parameter services (live changes handed to the pipeline, and kept for
//! a rebuilt one), `/diagnostics`, the subscriptions of the inputs the node declares
//! ([`Input`]: topic and QoS fixed per input), `/cmd_vel` for a node that commands, the
//! lifecycle ([`crate::lifecycle`], one [`PipelineSlot`]: `configure` builds the pipeline,
//! `activate` starts the ticks, `deactivate` sends the zero command, `cleanup` drops it), the
//! ticks ([`Cadence`]: a timer at the pipeline's rate, optionally a tick on a ready input, or
//! one per wake), and the stop sequence on SIGINT/SIGTERM: the zero command from an active
//! commanding node (an inactive one's zero would fight the node driving), the node's own
//! finish (its bag), "stopped" logged.
//!
//! A node declares the rest ([`Served`]): its inputs and what each does to its pipeline,
//! what a tick publishes, its `/diagnostics` while inactive, its start-up log, and what it
//! finishes on the way out. Only an active node ticks; an inactive one keeps taking its
//! inputs (a grid stays current), an unconfigured one discards them.
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context as _, Result};
use phantom_core::safety::VelocityCommand;
use phantom_msgs::{Imu, Odometry, Path, PointCloud2, PoseStamped, StringMsg, Twist};
use ros2_client::dds::rustdds::mio1::event::Source;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use ros2_client::{MessageInfo, Subscription};
use serde::{de::DeserializeOwned, Serialize};

use crate::dds::{reliable_qos, sensor_qos, RosNode};
use crate::diagnostics::Diagnostics;
use crate::lifecycle::Callback;
use crate::lifecycle_server::LifecycleServer;
use crate::lifecycle_slot::{Make, PipelineSlot};
use crate::node_common::{shutdown_flag, CmdVelPublisher, ThrottledLog};
use crate::ros_args::RosArgs;
use crate::ros_params::{self, ServedParams};

pub use crate::grid_served::{built, diag_layout, GridNode, ServedPipeline};

/// An input a node may subscribe to; its topic (before remapping) and QoS are the input's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// `/livox/lidar` (PointCloud2, sensor QoS).
    Cloud,
    /// `/bno055/imu` (Imu, sensor QoS).
    Imu,
    /// `/dlio/odom_node/odom` (Odometry, sensor QoS).
    Odom,
    /// `/phantom/waypoints` (nav_msgs/Path, reliable, depth 5).
    Path,
    /// `/goal_pose` (PoseStamped, reliable, depth 5).
    Goal,
    /// `/phantom/resume` (std_msgs/String, reliable, depth 10).
    Resume,
    /// `/cmd_vel` (Twist, reliable, depth 10): the twin's input.
    Cmd,
}

impl From<phantom_pipelines::NodeInput> for Input {
    /// A pipeline's input ([`phantom_pipelines::NodePipeline::INPUTS`]) as the node subscribes to it.
    fn from(input: phantom_pipelines::NodeInput) -> Self {
        use phantom_pipelines::NodeInput as N;
        match input {
            N::Cloud => Self::Cloud,
            N::Imu => Self::Imu,
            N::Odom => Self::Odom,
            N::Path => Self::Path,
            N::Goal => Self::Goal,
        }
    }
}

/// The node inputs of a pipeline's [`phantom_pipelines::NodePipeline::INPUTS`], in its order.
pub fn pipeline_inputs<P: phantom_pipelines::NodePipeline>() -> Vec<Input> {
    P::INPUTS.iter().map(|&i| Input::from(i)).collect()
}

impl Input {
    /// The topic, before remapping.
    pub fn topic(self) -> &'static str {
        match self {
            Self::Cloud => "/livox/lidar",
            Self::Imu => "/bno055/imu",
            Self::Odom => "/dlio/odom_node/odom",
            Self::Path => "/phantom/waypoints",
            Self::Goal => "/goal_pose",
            Self::Resume => "/phantom/resume",
            Self::Cmd => "/cmd_vel",
        }
    }
}

/// A received message of an [`Input`].
#[derive(Debug, Clone, Copy)]
pub enum Msg<'a> {
    /// A cloud.
    Cloud(&'a PointCloud2),
    /// An IMU sample.
    Imu(&'a Imu),
    /// Odometry.
    Odom(&'a Odometry),
    /// A route.
    Path(&'a Path),
    /// A goal.
    Goal(&'a PoseStamped),
    /// A person's note to resume.
    Resume(&'a StringMsg),
    /// A velocity command.
    Cmd(&'a Twist),
}

/// When a message was received: the node's clock, and the sample's DDS source timestamp.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    /// Receive time, ns.
    pub recv_ns: u64,
    /// The publisher's source timestamp, ns, when the sample has one.
    pub source_ns: Option<u64>,
}

/// What taking a message did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Taken {
    /// Taken.
    Taken,
    /// Taken, and the node is ready for an event-driven tick (a cloud's grid is built).
    Ready,
    /// Refused: the error line to log (throttled).
    Refused(String),
}

/// When an active node ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cadence {
    /// A timer of `period_ns`, its first tick one period after the node's first active
    /// cycle; `on_ready` also ticks on a [`Taken::Ready`] input (the timer then only guards
    /// staleness, one period after it).
    Timer {
        /// The period, ns.
        period_ns: u64,
        /// How a late timer catches up.
        catch_up: CatchUp,
        /// Tick on a ready input too.
        on_ready: bool,
    },
    /// Each time the loop wakes (an input arrived, or 50 ms passed).
    EveryWake,
}

/// How a timer that fell behind (suspended, overloaded) goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CatchUp {
    /// Skip the missed ticks: the next one period after now (the policy nodes).
    Skip,
    /// One tick at once, then the old cadence (the NMPC expert).
    Once,
    /// Every missed tick, back to back (the twin, whose steps are its simulated time).
    All,
}

impl CatchUp {
    /// The next tick after one due at `next_ns`, taken at `now_ns`.
    fn next_ns(self, next_ns: u64, now_ns: u64, period_ns: u64) -> u64 {
        match self {
            Self::Skip => crate::node_common::next_tick_ns(next_ns, now_ns, period_ns),
            Self::Once => (next_ns + period_ns).max(now_ns + 1),
            Self::All => next_ns + period_ns,
        }
    }
}

/// What a node's hooks work with: the participant, the node's name, `/diagnostics`, the
/// throttled log and `/cmd_vel` (a node that commands).
#[allow(missing_debug_implementations)] // holds ros2_client endpoints
pub struct Cx<'a> {
    /// The participant (clock, log).
    pub ros: &'a RosNode,
    /// The node's name.
    pub node: &'a str,
    /// `/diagnostics`.
    pub diagnostics: &'a mut Diagnostics,
    /// Throttled error and warning lines.
    pub errors: &'a mut ThrottledLog,
    /// `/cmd_vel`, when the node commands.
    pub cmd: Option<&'a CmdVelPublisher>,
}

impl Cx<'_> {
    /// Publishes `cmd` at `now_ns`; a failure is logged, not fatal (a slow reader backs up
    /// the reliable writer: this command is dropped, not the node).
    pub fn command(&mut self, cmd: VelocityCommand, now_ns: u64) {
        if let Some(Err(e)) = self.cmd.map(|c| c.publish(cmd, now_ns)) {
            self.errors.error(self.ros, e.to_string(), now_ns);
        }
    }

    /// The start-up line of a commanding node: `describe`, the domain, the command topic and
    /// type, the lifecycle state.
    pub fn commanding_line(&self, describe: &str, cmd_topic: &str, state: &str) -> String {
        format!(
            "{}: {describe}, domain {}, cmd_vel on {cmd_topic} ({}), {state}",
            self.node,
            self.ros.domain_id,
            self.cmd.map_or("none", CmdVelPublisher::kind),
        )
    }
}

/// A node the loop serves: its pipeline and parameters, its inputs, its ticks and outputs.
/// The value itself holds the node's own publishers and hooks (made once at start, kept over
/// the pipeline's rebuilds).
pub trait Served {
    /// The pipeline the lifecycle builds.
    type Pipeline;
    /// The node's parameters (served on the parameter services).
    type Params: Serialize + DeserializeOwned + Clone + Send + 'static;
    /// The inputs to subscribe to, in the order a cycle takes them: a pipeline's own
    /// ([`pipeline_inputs`]), and the node's besides (`/phantom/resume`; the twin's and the
    /// recorder's, which have no [`phantom_pipelines::NodePipeline`]).
    fn inputs(&self) -> Vec<Input>;
    /// Sources of the node's own besides the inputs (the recorder's topics), polled too.
    fn sources(&mut self) -> Vec<&mut dyn Source> {
        Vec::new()
    }
    /// A received message for a configured pipeline. An `Err` ends the node.
    fn take(
        &mut self,
        p: &mut Self::Pipeline,
        msg: Msg<'_>,
        at: Received,
        cx: &mut Cx<'_>,
    ) -> Result<Taken>;
    /// When the pipeline ticks.
    fn cadence(&self, p: &Self::Pipeline) -> Cadence;
    /// One tick of an active node at `now_ns`. An `Err` ends the node.
    fn tick(&mut self, p: &mut Self::Pipeline, now_ns: u64, cx: &mut Cx<'_>) -> Result<()>;
    /// After an active node's pass (ticked or not), `ready`: a ready input arrived in it.
    fn settled(&mut self, _p: &Self::Pipeline, _ready: bool) {}
    /// A pass of a node that is not active (its own sources' samples are dropped).
    fn idle(&mut self) {}
    /// Parameters an operator changed while running: the line to log, or the error's.
    fn apply(&mut self, p: &mut Self::Pipeline, changed: &Self::Params) -> Result<String, String>;
    /// `/diagnostics` values of a node that is not active.
    fn inactive_values(&self) -> Vec<(String, String)> {
        Vec::new()
    }
    /// The node is up (autostarted, if it autostarts) in lifecycle `state`: what it does
    /// first, and its start-up log lines.
    fn started(&mut self, state: &str, cx: &mut Cx<'_>) -> Result<Vec<String>>;
    /// The pipeline's stop on the way out of an active node (its zero command latched).
    fn stop(&mut self, _p: &mut Self::Pipeline) {}
    /// The node's own last words, after the stop (a bag finished).
    fn finish(&mut self, _p: Option<&Self::Pipeline>, _ros: &RosNode) -> Result<()> {
        Ok(())
    }
}

/// What the loop is told about the node's outputs.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// The node's name.
    pub node: String,
    /// `/cmd_vel` for a node that commands: (`TwistStamped` instead of `Twist`, its frame).
    pub cmd_vel: Option<(bool, String)>,
    /// Publish `/diagnostics` (the recorder does not).
    pub diagnostics: bool,
    /// Configure and activate at start (`autostart`, [`crate::params::NodeLevel`]).
    pub autostart: bool,
}

/// The subscriptions of the declared inputs, in order.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
enum Sub {
    Cloud(Subscription<PointCloud2>),
    Imu(Subscription<Imu>),
    Odom(Subscription<Odometry>),
    Path(Subscription<Path>),
    Goal(Subscription<PoseStamped>),
    Resume(Subscription<StringMsg>),
    Cmd(Subscription<Twist>),
}

impl Sub {
    fn new(ros: &mut RosNode, input: Input, args: &RosArgs) -> Result<Self> {
        let name = args.remap(input.topic());
        let (sensor, reliable5, reliable10) = (sensor_qos(), reliable_qos(5), reliable_qos(10));
        Ok(match input {
            Input::Cloud => Self::Cloud(ros.subscribe(&name, &sensor)?),
            Input::Imu => Self::Imu(ros.subscribe(&name, &sensor)?),
            Input::Odom => Self::Odom(ros.subscribe(&name, &sensor)?),
            Input::Path => Self::Path(ros.subscribe(&name, &reliable5)?),
            Input::Goal => Self::Goal(ros.subscribe(&name, &reliable5)?),
            Input::Resume => Self::Resume(ros.subscribe(&name, &reliable10)?),
            Input::Cmd => Self::Cmd(ros.subscribe(&name, &reliable10)?),
        })
    }

    fn source(&mut self) -> &mut dyn Source {
        match self {
            Self::Cloud(s) => s,
            Self::Imu(s) => s,
            Self::Odom(s) => s,
            Self::Path(s) => s,
            Self::Goal(s) => s,
            Self::Resume(s) => s,
            Self::Cmd(s) => s,
        }
    }
}

/// The source timestamp of a sample, ns.
pub fn source_ns(info: &MessageInfo) -> Option<u64> {
    info.source_timestamp()
        .and_then(|t| u64::try_from(t.to_nanos()).ok())
}

/// Takes every sample of `sub` (named `name`), handing each to `take`; an undecodable one
/// is logged and ends the drain.
fn drain_one<T>(
    sub: &Subscription<T>,
    name: &str,
    cx: &mut Cx<'_>,
    take: &mut dyn FnMut(&T, Received, &mut Cx<'_>) -> Result<()>,
) -> Result<()>
where
    T: 'static + serde::de::DeserializeOwned,
{
    loop {
        match sub.take() {
            Ok(Some((msg, info))) => {
                let at = Received {
                    recv_ns: cx.ros.now_ns(),
                    source_ns: source_ns(&info),
                };
                take(&msg, at, cx)?;
            }
            Ok(None) => return Ok(()),
            Err(e) => {
                let now = cx.ros.now_ns();
                cx.errors
                    .error(cx.ros, format!("{name}: undecodable message: {e:?}"), now);
                return Ok(());
            }
        }
    }
}

/// The node's DDS ends the loop owns: the inputs, `/cmd_vel` and the poller.
#[allow(missing_debug_implementations)] // ros2_client endpoints are not Debug
struct Io {
    subs: Vec<(Sub, String)>,
    cmd: Option<CmdVelPublisher>,
    poll: Poll,
    events: Events,
}

impl Io {
    fn new<S: Served>(
        ros: &mut RosNode,
        node: &mut S,
        settings: &LoopSettings,
        args: &RosArgs,
    ) -> Result<Self> {
        let mut subs = Vec::new();
        for input in node.inputs() {
            subs.push((Sub::new(ros, input, args)?, args.remap(input.topic())));
        }
        let cmd = match &settings.cmd_vel {
            Some((stamped, frame)) => Some(CmdVelPublisher::new(
                ros,
                &args.remap("/cmd_vel"),
                *stamped,
                frame,
            )?),
            None => None,
        };
        let mut io = Self {
            subs,
            cmd,
            poll: Poll::new().context("creating the poller")?,
            events: Events::with_capacity(64),
        };
        let registry = io.poll.registry();
        let mut k = 0;
        for (sub, _) in &mut io.subs {
            registry.register(sub.source(), Token(k), Interest::READABLE)?;
            k += 1;
        }
        for source in node.sources() {
            registry.register(source, Token(k), Interest::READABLE)?;
            k += 1;
        }
        Ok(io)
    }

    /// Waits for an input, at most `wait`.
    fn wait(&mut self, wait: Duration) -> Result<()> {
        match self.poll.poll(&mut self.events, Some(wait)) {
            Err(e) if e.kind() != std::io::ErrorKind::Interrupted => {
                Err(e).context("polling subscriptions")
            }
            _ => Ok(()),
        }
    }
}

/// Hands every received input to `pipeline` through `node` (dropped while unconfigured);
/// whether a ready input arrived.
fn drain<S: Served>(
    subs: &[(Sub, String)],
    node: &mut S,
    mut pipeline: Option<&mut S::Pipeline>,
    cx: &mut Cx<'_>,
) -> Result<bool> {
    let mut ready = false;
    for (sub, name) in subs {
        let mut hand = |msg: Msg<'_>, at: Received, cx: &mut Cx<'_>| -> Result<()> {
            let Some(p) = pipeline.as_deref_mut() else {
                return Ok(());
            };
            match node.take(p, msg, at, cx)? {
                Taken::Taken => {}
                Taken::Ready => ready = true,
                Taken::Refused(line) => cx.errors.error(cx.ros, line, at.recv_ns),
            }
            Ok(())
        };
        macro_rules! each {
            ($s:expr, $variant:ident) => {
                drain_one($s, name, cx, &mut |m, at, cx: &mut Cx<'_>| {
                    hand(Msg::$variant(m), at, cx)
                })?
            };
        }
        match sub {
            Sub::Cloud(s) => each!(s, Cloud),
            Sub::Imu(s) => each!(s, Imu),
            Sub::Odom(s) => each!(s, Odom),
            Sub::Path(s) => each!(s, Path),
            Sub::Goal(s) => each!(s, Goal),
            Sub::Resume(s) => each!(s, Resume),
            Sub::Cmd(s) => each!(s, Cmd),
        }
    }
    Ok(ready)
}

/// The ticks of an active node: the timer (`None` until the first active pass).
#[derive(Debug, Default)]
struct Timer {
    next_ns: Option<u64>,
}

impl Timer {
    /// How long to wait for input at `now_ns`: to the next tick, at most 50 ms (the lifecycle
    /// and parameter services are answered between waits).
    fn wait(&self, now_ns: u64, active: bool) -> Duration {
        crate::node_common::input_wait(self.next_ns.filter(|_| active), now_ns)
    }

    /// Whether a tick is due at `now_ns` (moving the timer on when it is).
    fn due(&mut self, cadence: Cadence, now_ns: u64, ready: bool) -> bool {
        let Cadence::Timer {
            period_ns,
            catch_up,
            on_ready,
        } = cadence
        else {
            return true;
        };
        let next_ns = *self.next_ns.get_or_insert(now_ns + period_ns);
        let on_input = on_ready && ready;
        if now_ns < next_ns && !on_input {
            return false;
        }
        self.next_ns = Some(if on_input {
            now_ns + period_ns
        } else {
            catch_up.next_ns(next_ns, now_ns, period_ns)
        });
        true
    }
}

/// Serves `node` with the pipeline `make` builds until SIGINT/SIGTERM, with `params` on the
/// parameter services and the lifecycle services (module docs).
pub fn serve<S: Served>(
    make: Make<'_, S::Pipeline, S::Params>,
    params: &S::Params,
    served: ServedParams<S::Params>,
    settings: &LoopSettings,
    args: &RosArgs,
    new_node: impl FnOnce(&mut RosNode) -> Result<S>,
) -> Result<()> {
    let name = settings.node.as_str();
    let (options, mut live) = ros_params::node_options(params, served);
    let mut ros = RosNode::start_with(name, args, options)?;
    let mut diagnostics = if settings.diagnostics {
        Diagnostics::new(&mut ros, &args.remap("/diagnostics"), name)?
    } else {
        Diagnostics::off(name)
    };
    let mut node = new_node(&mut ros)?;
    let mut io = Io::new(&mut ros, &mut node, settings, args)?;
    let mut lifecycle = LifecycleServer::new(&mut ros, args)?;
    let mut slot = PipelineSlot::new(make);
    if settings.autostart {
        lifecycle.autostart(&ros, &mut |c: Callback| slot.on(c, io.cmd.as_ref(), &ros))?;
    }
    let term = shutdown_flag()?;
    let mut errors = ThrottledLog::default();
    // What the node's hooks are handed, made afresh where the loop's own borrows allow.
    macro_rules! cx {
        () => {
            Cx {
                ros: &ros,
                node: name,
                diagnostics: &mut diagnostics,
                errors: &mut errors,
                cmd: io.cmd.as_ref(),
            }
        };
    }
    let mut cx = cx!();
    for line in node.started(&lifecycle.state_label(), &mut cx)? {
        ros.log(LogLevel::Info, &line);
    }
    let mut timer = Timer::default();
    while !term.load(Ordering::Relaxed) {
        io.wait(timer.wait(ros.now_ns(), lifecycle.is_active()))?;
        lifecycle.serve(&ros, &mut |c: Callback| slot.on(c, io.cmd.as_ref(), &ros));
        let mut cx = cx!();
        let ready = drain(&io.subs, &mut node, slot.pipeline.as_mut(), &mut cx)?;
        if let Some(changed) = live.changed() {
            if let Some(p) = slot.pipeline.as_mut() {
                match node.apply(p, &changed) {
                    Ok(line) => ros.log(LogLevel::Info, &format!("{name}: {line}")),
                    Err(e) => errors.error(&ros, format!("{name}: {e}"), ros.now_ns()),
                }
            }
            slot.changed = Some(changed);
        }
        let now_ns = ros.now_ns();
        let mut cx = cx!();
        match slot.pipeline.as_mut() {
            Some(p) if lifecycle.is_active() => {
                if timer.due(node.cadence(p), now_ns, ready) {
                    node.tick(p, now_ns, &mut cx)?;
                    slot.drove = true;
                }
                node.settled(p, ready);
            }
            _ => {
                timer.next_ns = None;
                node.idle();
                lifecycle.report_inactive(&mut diagnostics, now_ns, node.inactive_values());
            }
        }
    }
    stop(
        &mut node,
        &mut slot,
        &lifecycle,
        io.cmd.as_ref(),
        &ros,
        name,
    )
}

/// The stop sequence: an active commanding node's pipeline stopped and its zero command
/// sent; "stopped" logged; the node's own finish.
fn stop<S: Served>(
    node: &mut S,
    slot: &mut PipelineSlot<'_, S::Pipeline, S::Params>,
    lifecycle: &LifecycleServer,
    cmd: Option<&CmdVelPublisher>,
    ros: &RosNode,
    name: &str,
) -> Result<()> {
    match cmd {
        Some(cmd) if lifecycle.is_active() => {
            if let Some(p) = slot.pipeline.as_mut() {
                node.stop(p);
            }
            cmd.stop(ros, name)?;
        }
        // Another node may be driving: an inactive node's zero would fight it.
        Some(_) => ros.log(
            LogLevel::Info,
            &format!("{name}: stopped ({})", lifecycle.state_label()),
        ),
        None => ros.log(LogLevel::Info, &format!("{name}: stopped")),
    }
    node.finish(slot.pipeline.as_ref(), ros)
}
