//! One expert episode in the twin: the expert at its control period, the twin at its step,
//! samples at every twin step. Pure and deterministic.
use phantom_core::expert::status::BrakeReason;
use phantom_core::expert::{
    NmpcExpert, NmpcSettings, NmpcStatus, RobotState, RowChange, RowChangePhase, RowChangeSettings,
};
use phantom_core::twin::{Twin, TwinInput, TwinState};

/// Which expert drives.
#[derive(Debug, Clone)]
pub enum ExpertSpec {
    /// The NMPC waypoint follower with a named configuration.
    Nmpc {
        /// Configuration name (from `params/nmpc_expert.yaml`).
        config: String,
        /// Its settings.
        settings: Box<NmpcSettings>,
        /// The route.
        waypoints: Vec<[f64; 2]>,
    },
    /// The row-change heuristic.
    RowChange {
        /// Its settings.
        settings: RowChangeSettings,
    },
}

impl ExpertSpec {
    /// `nmpc` or `row_change`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Nmpc { .. } => "nmpc",
            Self::RowChange { .. } => "row_change",
        }
    }

    /// The configuration's name.
    pub fn config(&self) -> String {
        match self {
            Self::Nmpc { config, .. } => config.clone(),
            Self::RowChange { settings } => format!(
                "{}_{}",
                match settings.direction {
                    phantom_core::expert::TurnDirection::Left => "left",
                    phantom_core::expert::TurnDirection::Right => "right",
                },
                settings.rows_to_skip + 1
            ),
        }
    }
}

/// One twin step of an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the episode start, ns.
    pub t_ns: u64,
    /// The twin's state after the step.
    pub state: TwinState,
    /// The command held over the step.
    pub cmd: TwinInput,
    /// True on steps where the expert issued a new command (its control period).
    pub new_cmd: bool,
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// The expert finished its task (route done / row entered).
    Done,
    /// The time limit ran out.
    TimedOut,
}

/// A finished episode.
#[derive(Debug, Clone)]
pub struct Episode {
    /// Every twin step.
    pub samples: Vec<Sample>,
    /// The reference the expert followed (waypoints, or the planned row-change path).
    pub reference: Vec<[f64; 2]>,
    /// How it ended.
    pub end: EpisodeEnd,
}

/// The row change's planned path from `start` (exit straight, half-turn of the row shift, enter
/// straight), for the recorded reference.
fn row_change_reference(s: &RowChangeSettings, start: &TwinState) -> Vec<[f64; 2]> {
    let side = match s.direction {
        phantom_core::expert::TurnDirection::Left => 1.0,
        phantom_core::expert::TurnDirection::Right => -1.0,
    };
    let r = 0.5 * s.shift_m();
    let (sn, cs) = start.theta_rad.sin_cos();
    let to_world = |x: f64, y: f64| [start.x_m + cs * x - sn * y, start.y_m + sn * x + cs * y];
    let mut pts = vec![to_world(0.0, 0.0), to_world(s.exit_distance_m, 0.0)];
    for i in 1..=12 {
        let a = std::f64::consts::PI * f64::from(i) / 12.0;
        pts.push(to_world(
            s.exit_distance_m + r * a.sin(),
            side * r * (1.0 - a.cos()),
        ));
    }
    pts.push(to_world(
        s.exit_distance_m - s.enter_distance_m,
        side * 2.0 * r,
    ));
    pts
}

/// Longest an NMPC episode brakes at its goal before it ends without standing still, s.
pub const GOAL_SETTLE_S: f64 = 1.0;

/// Runs one episode of at most `max_duration_s`.
pub fn run(
    spec: &ExpertSpec,
    twin: &mut Twin,
    start: TwinState,
    max_duration_s: f64,
) -> Result<Episode, String> {
    let dt_s = 0.02;
    twin.set_state(start);
    let steps = (max_duration_s / dt_s).ceil() as u64;
    let mut samples = Vec::with_capacity(steps as usize);
    let mut cmd = TwinInput::default();
    let robot = |s: &TwinState| RobotState::from(s);
    match spec {
        ExpertSpec::Nmpc {
            settings,
            waypoints,
            ..
        } => {
            let mut expert = NmpcExpert::new(settings).map_err(|e| e.to_string())?;
            expert.set_waypoints(waypoints).map_err(|e| e.to_string())?;
            let period = ((settings.dt_s / dt_s).round() as u64).max(1);
            let mut braking_at_goal_s = 0.0;
            for k in 0..steps {
                let t_ns = (k as f64 * dt_s * 1e9) as u64;
                let new_cmd = k % period == 0;
                if new_cmd {
                    let out = expert.step(&robot(twin.state()), t_ns);
                    cmd = TwinInput::new(out.v_m_s, out.omega_rad_s);
                    let at_goal = out.status == NmpcStatus::Braking(BrakeReason::GoalReached);
                    braking_at_goal_s = if at_goal {
                        braking_at_goal_s + settings.dt_s
                    } else {
                        0.0
                    };
                    // Done once the robot stands, or once the expert has braked at the goal
                    // for GOAL_SETTLE_S: on a slope (a constant world force) the twin's
                    // velocity loop settles at a creep it cannot brake out of.
                    if at_goal
                        && (twin.state().v_m_s.abs() < 0.02 || braking_at_goal_s >= GOAL_SETTLE_S)
                    {
                        return Ok(Episode {
                            samples,
                            reference: waypoints.clone(),
                            end: EpisodeEnd::Done,
                        });
                    }
                }
                let state = twin.step(cmd, dt_s);
                samples.push(Sample {
                    t_ns: t_ns + (dt_s * 1e9) as u64,
                    state,
                    cmd,
                    new_cmd,
                });
            }
            Ok(Episode {
                samples,
                reference: waypoints.clone(),
                end: EpisodeEnd::TimedOut,
            })
        }
        ExpertSpec::RowChange { settings } => {
            let mut expert = RowChange::new(settings.clone()).map_err(|e| e.to_string())?;
            let reference = row_change_reference(settings, &start);
            // The heuristic runs at 10 Hz, the rate of the grid policies that replace it.
            let period = 5;
            for k in 0..steps {
                let t_ns = (k as f64 * dt_s * 1e9) as u64;
                let new_cmd = k % period == 0;
                if new_cmd {
                    let out = expert.step(&robot(twin.state()), t_ns);
                    cmd = TwinInput::new(out.v_m_s, out.omega_rad_s);
                    match out.phase {
                        RowChangePhase::Done => {
                            return Ok(Episode {
                                samples,
                                reference,
                                end: EpisodeEnd::Done,
                            })
                        }
                        RowChangePhase::TimedOut => {
                            return Ok(Episode {
                                samples,
                                reference,
                                end: EpisodeEnd::TimedOut,
                            })
                        }
                        _ => {}
                    }
                }
                let state = twin.step(cmd, dt_s);
                samples.push(Sample {
                    t_ns: t_ns + (dt_s * 1e9) as u64,
                    state,
                    cmd,
                    new_cmd,
                });
            }
            Ok(Episode {
                samples,
                reference,
                end: EpisodeEnd::TimedOut,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phantom_core::expert::NmpcSettings;
    use phantom_core::twin::TwinParams;

    fn nmpc_episode(params: &TwinParams) -> Episode {
        let spec = ExpertSpec::Nmpc {
            config: "baseline".into(),
            // The expert predicting with the robot it drives (`phantom sim --model-from-twin`).
            settings: Box::new(NmpcSettings::default().with_twin(params)),
            waypoints: vec![[1.5, 0.0], [3.0, 0.5]],
        };
        let mut twin = Twin::new(params).expect("twin");
        run(&spec, &mut twin, TwinState::default(), 40.0).expect("episode")
    }

    /// On a slope the twin's velocity loop settles at a creep the expert cannot brake out of;
    /// the episode still ends at the goal, GOAL_SETTLE_S after the expert braked there, and on
    /// level ground it ends as soon as the robot stands.
    #[test]
    fn an_episode_on_a_slope_ends_at_its_goal() {
        let level = nmpc_episode(&TwinParams::default());
        assert_eq!(level.end, EpisodeEnd::Done);
        let last = level.samples.last().expect("samples").state;
        assert!(last.v_m_s.abs() < 0.05, "stands at the end: {last:?}");
        let mut slope = TwinParams::default();
        slope
            .effects
            .push(phantom_core::twin::EffectName::ExternalForce);
        // 15 N along world +x: about a 6° slope for the 14.5 kg robot, downhill ahead.
        slope.external_force.force_x_n = 15.0;
        let on_slope = nmpc_episode(&slope);
        assert_eq!(on_slope.end, EpisodeEnd::Done, "timed out on the slope");
        let end = on_slope.samples.last().expect("samples").state;
        let goal = [3.0, 0.5];
        let miss = ((end.x_m - goal[0]).powi(2) + (end.y_m - goal[1]).powi(2)).sqrt();
        assert!(miss < 0.6, "ended {miss:.2} m from the goal");
    }
}
