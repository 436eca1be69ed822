use super::*;
use phantom_core::expert::{RobotState, RowChangePhase};
use phantom_core::twin::EffectName;
use phantom_core::world::row_change_path;
use phantom_core::world::row_change_path::{
    ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M, ROW_CHANGE_START_M,
};
use rand::SeedableRng;

fn row_change_env(seed: u64) -> (Env, Pcg64, Vec<f32>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut env = Env::new(Task::ROW_CHANGE, &training_grid(), &mut rng);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(&mut rng, &mut obs);
    (env, rng, obs)
}

#[test]
fn the_row_change_drives_the_twin_through_the_nodes_rate_limits() {
    let (mut env, mut rng, mut obs) = row_change_env(77);
    // From rest, full speed asked: one 0.1 s step moves at most 1.5 m/s² × 0.1 s.
    let out = env.step([1.2, 6.0], &mut rng, &mut obs);
    assert!(!out.done);
    let s = env.twin_state();
    assert!(s.v_m_s <= 0.15 + 1e-6, "v {}", s.v_m_s);
    assert!(
        s.omega_rad_s.abs() <= 0.8 + 0.5 + 1e-6,
        "ω {}",
        s.omega_rad_s
    );
    // What a conditioned decoder is fed back is the limited command, as in the node: one
    // rate-limited step up from the previous one.
    let next = env.step([1.2, 6.0], &mut rng, &mut obs);
    let dv = next.commanded[0] - out.commanded[0];
    let dw = next.commanded[1] - out.commanded[1];
    assert!(
        (dv - 0.15).abs() < 1e-5,
        "{:?} → {:?}",
        out.commanded,
        next.commanded
    );
    assert!(
        (dw - 0.8).abs() < 1e-5,
        "{:?} → {:?}",
        out.commanded,
        next.commanded
    );
    // Every task drives through the same filter: the under-canopy one too.
    let mut rng = Pcg64::seed_from_u64(77);
    let mut uc = Env::new(Task::UNDER_CANOPY, &training_grid(), &mut rng);
    let mut obs = vec![0.0; uc.obs_dim()];
    uc.reset(&mut rng, &mut obs);
    let first = uc.step([1.2, 6.0], &mut rng, &mut obs);
    let second = uc.step([1.2, 6.0], &mut rng, &mut obs);
    let dv = second.commanded[0] - first.commanded[0];
    assert!((dv - 0.15).abs() < 1e-5, "{first:?} → {second:?}");
}

#[test]
fn episodes_drive_the_twin_they_are_given() {
    // The same spawn and commands in the default twin (ω gain 0.7) and a calibrated one
    // (0.35): the calibrated robot turns about half as far.
    let turned = |gain: Option<f64>| {
        let mut rng = Pcg64::seed_from_u64(5);
        let mut env = Env::new(Task::WAYPOINT, &training_grid(), &mut rng);
        if let Some(g) = gain {
            let mut p = TwinParams::default();
            p.omega_gain.gain = g;
            env.set_twin_params(&p);
        }
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut rng, &mut obs);
        let th0 = env.twin_state().theta_rad;
        for _ in 0..10 {
            env.step([0.0, 1.0], &mut rng, &mut obs);
        }
        env.twin_state().theta_rad - th0
    };
    let (default, calibrated) = (turned(None), turned(Some(0.35)));
    let ratio = calibrated / default;
    assert!((0.4..0.6).contains(&ratio), "{default} vs {calibrated}");
}

#[test]
fn episodes_draw_the_identified_parameters_within_their_intervals() {
    // A calibrated twin whose yaw gain sysid bounds to [0.2, 0.7]: each episode draws its
    // own, so the same commands turn the robot by amounts spanning that range.
    let mut p = TwinParams::default();
    p.omega_gain.gain = 0.45;
    p.uncertainty
        .insert(EffectName::OmegaGain, "gain", [0.2, 0.7]);
    p.validate().expect("valid");
    let mut rng = Pcg64::seed_from_u64(8);
    let mut env = Env::new(Task::WAYPOINT, &training_grid(), &mut rng);
    env.set_twin_params(&p);
    let mut obs = vec![0.0; env.obs_dim()];
    let turns: Vec<f64> = (0..16)
        .map(|_| {
            env.reset(&mut rng, &mut obs);
            let th0 = env.twin_state().theta_rad;
            for _ in 0..5 {
                env.step([0.0, 1.0], &mut rng, &mut obs);
            }
            env.twin_state().theta_rad - th0
        })
        .collect();
    let (lo, hi) = turns
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(*t), b.max(*t)));
    assert!(hi > 1.8 * lo, "turns {turns:?}");
}

#[test]
fn the_row_change_observation_ends_with_the_routes_next_waypoint() {
    for seed in 0..20 {
        let (mut env, mut rng, mut obs) = row_change_env(300 + seed);
        let n = env.grid.grid().observation_len();
        assert_eq!(obs.len(), n + 2);
        // A full maneuver: the exit point 1.5 m (± the start's 0.15 m) straight ahead.
        let w = [obs[n], obs[n + 1]];
        assert!((1.3..=1.7).contains(&w[0]) && w[1].abs() < 0.12, "{w:?}");
        // The row-change expert's run ends with the route at its goal.
        let mut expert =
            row_change_expert(env.field.as_ref().expect("grid task")).expect("valid settings");
        for i in 0..300u64 {
            let out = expert.step(&RobotState::from(env.twin_state()), i * 100_000_000);
            let last = env.row_change_route().expect("row change").clone();
            if env
                .step(
                    [out.v_m_s as f32, out.omega_rad_s as f32],
                    &mut rng,
                    &mut obs,
                )
                .done
            {
                assert_eq!(last.next_index(), last.waypoints().len() - 1, "seed {seed}");
                break;
            }
        }
    }
}

#[test]
fn row_change_path_runs_from_the_row_into_the_neighbours_mouth() {
    let (env, ..) = row_change_env(1);
    let field = env.field.as_ref().expect("grid task");
    let path = row_change_path(field, 0);
    let s = field.settings();
    let start = path.at(0.0);
    let (x0, y0) = field.corridor_point(0, s.row_length_m - ROW_CHANGE_START_M);
    assert!((start.x_m - x0).hypot(start.y_m - y0) < 1e-9);
    let end = path.at(1.0);
    let (x1, y1) = field.corridor_point(1, s.row_length_m);
    assert!((end.x_m - x1).hypot(end.y_m - y1) < 1e-9);
    let turned = end.theta_rad - s.pose.theta_rad;
    assert!((turned - std::f64::consts::PI).abs() < 1e-9);
    // Continuous: samples 1/400 of the length apart are at most that far apart (+1% for
    // the bent first leg, counted along x).
    let step = path.length_m() / 400.0;
    for i in 0..400 {
        let (a, b) = (path.at(i as f64 / 400.0), path.at((i + 1) as f64 / 400.0));
        assert!((a.x_m - b.x_m).hypot(a.y_m - b.y_m) <= 1.01 * step);
    }
    // The goal lies ROW_CHANGE_GOAL_INSIDE_M beyond the path's end.
    let g = field
        .next_row_goal(0, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
        .expect("corridor 1");
    let d = (g.x_m - end.x_m).hypot(g.y_m - end.y_m);
    assert!((d - ROW_CHANGE_GOAL_INSIDE_M).abs() < 0.05, "{d}");
}

#[test]
fn row_change_path_is_collision_free_and_outside_the_goal() {
    for seed in 0..20 {
        let (env, ..) = row_change_env(seed);
        let field = env.field.as_ref().expect("grid task");
        for k in 0..field.corridors() - 1 {
            let path = row_change_path(field, k);
            let g = field
                .next_row_goal(k, true, ROW_CHANGE_GOAL_INSIDE_M, ROW_CHANGE_GOAL_RADIUS_M)
                .expect("k + 1");
            for i in 0..=200 {
                let p = path.at(i as f64 / 200.0);
                assert!(
                    !env.twin.footprint().collides(field.index(), &p),
                    "seed {seed} k {k} u {i}"
                );
                assert!(!g.contains(p.x_m, p.y_m));
            }
        }
    }
}

/// The task is solvable by the expert that made the Stage I row-change demonstrations,
/// with the twin's domain randomization, from the maneuver's start.
#[test]
fn the_row_change_expert_solves_the_row_change_task() {
    let (mut succ, mut collided, n) = (0, 0, 40);
    for seed in 0..n {
        let (mut env, mut rng, mut obs) = row_change_env(100 + seed);
        let mut expert =
            row_change_expert(env.field.as_ref().expect("grid task")).expect("valid settings");
        for i in 0..(ROW_CHANGE_TIME_LIMIT_S / CONTROL_DT_S) as u64 + 1 {
            let out = expert.step(&RobotState::from(env.twin.state()), i * 100_000_000);
            let r = env.step(
                [out.v_m_s as f32, out.omega_rad_s as f32],
                &mut rng,
                &mut obs,
            );
            if r.done {
                succ += usize::from(r.success);
                collided += usize::from(!r.success && r.reward < 0.0);
                break;
            }
            assert_ne!(expert.phase(), RowChangePhase::TimedOut);
        }
    }
    // The spawn's ±0.15 rad heading error tilts the expert's row frame (fixed at its
    // first step), so a few episodes may clip a stem.
    assert!(
        succ * 10 >= n as usize * 9,
        "{succ}/{n} ({collided} collisions)"
    );
}

#[test]
fn a_time_out_is_penalised_as_a_collision() {
    for (task, want) in [(Task::ROW_CHANGE, -1.0), (Task::UNDER_CANOPY, -1.0)] {
        let mut rng = Pcg64::seed_from_u64(7);
        let mut env = Env::new(task, &training_grid(), &mut rng);
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut rng, &mut obs);
        // Standing still, without the external-force DR (it would push the robot into a
        // row), in the open: the headland (row change) or before the rows (under-canopy).
        let field = env.field.clone().expect("grid task");
        let at = if task == Task::ROW_CHANGE {
            row_change_path(&field, 0).at(0.6)
        } else {
            field.corridor_entry(0, 0.5)
        };
        let still = EpisodeRandomization {
            v_efficiency: [1.0; 2],
            omega_efficiency: [1.0; 2],
            force_x_n: [0.0; 2],
            force_y_n: [0.0; 2],
            ..EpisodeRandomization::default()
        };
        env.twin = RandomizedTwin::new(TwinParams::default(), &still, &mut rng);
        env.twin.set_state(TwinState {
            x_m: at.x_m,
            y_m: at.y_m,
            theta_rad: at.theta_rad,
            v_m_s: 0.0,
            omega_rad_s: 0.0,
        });
        let last = loop {
            let r = env.step([0.0, 0.0], &mut rng, &mut obs);
            if r.done {
                break r;
            }
        };
        assert!(!last.success);
        assert!(last.timed_out && !last.collided, "{task:?}");
        assert_eq!(last.reward, want, "{task:?}");
    }
}

#[test]
fn spawns_along_the_path_cover_the_maneuver_and_eval_starts_at_its_start() {
    let mut rng = Pcg64::seed_from_u64(3);
    let mut env = Env::new(Task::ROW_CHANGE, &training_grid(), &mut rng);
    let mut obs = vec![0.0; env.obs_dim()];
    let heading_change = |env: &Env| {
        let f = env.field.as_ref().expect("grid task");
        (env.twin.state().theta_rad - f.settings().pose.theta_rad).abs()
    };
    // At the start: the rows' heading (≤ atan(0.02 · 5 m) at the start) ± 0.15 rad.
    for _ in 0..20 {
        env.reset(&mut rng, &mut obs);
        assert!(heading_change(&env) <= 0.1f64.atan() + 0.15 + 1e-9);
    }
    env.spawn.along_path = 1.0;
    let turned = (0..50)
        .filter(|_| {
            env.reset(&mut rng, &mut obs);
            heading_change(&env) > 1.0
        })
        .count();
    assert!((10..50).contains(&turned), "{turned}");
}

#[test]
fn critic_extras_count_down_the_time_and_see_the_goal_in_the_robot_frame() {
    let (mut env, mut rng, mut obs) = row_change_env(9);
    let mut ext = [0.0f32; CRITIC_EXTRAS];
    env.critic_extras(&mut ext);
    assert!((ext[0] - 1.0).abs() < 1e-6, "{ext:?}");
    // At the start the goal (the neighbour corridor on the left, back down the rows) lies
    // to the robot's left.
    assert!(ext[4] > 0.3, "{ext:?}");
    env.step([0.3, 0.0], &mut rng, &mut obs);
    let mut after = [0.0f32; CRITIC_EXTRAS];
    env.critic_extras(&mut after);
    assert!(after[0] < ext[0] && after[1] > 0.0, "{after:?}");
}

#[test]
fn the_curriculum_floor_keeps_spawns_past_it() {
    // Progress ≥ 0.9 is past the half circle (it ends at u ≈ 0.84 for any spacing): every
    // spawn faces back along the rows (|Δθ| ≈ π ± 0.15).
    let mut rng = Pcg64::seed_from_u64(4);
    let mut env = Env::new(Task::ROW_CHANGE, &training_grid(), &mut rng);
    let mut obs = vec![0.0; env.obs_dim()];
    env.spawn = SpawnWindow {
        along_path: 1.0,
        progress_min: 0.9,
        progress_max: 0.95,
    };
    for _ in 0..30 {
        env.reset(&mut rng, &mut obs);
        let f = env.field.as_ref().expect("grid task");
        let d = env.twin.state().theta_rad - f.settings().pose.theta_rad;
        assert!(d.cos() < (std::f64::consts::PI - 0.2).cos(), "Δθ {d}");
    }
}

#[test]
fn one_and_several_threads_step_the_same_rollouts() {
    let run = |threads: usize| {
        let mut envs = VecEnv::new(Task::ROW_CHANGE, 5, 11, |e| {
            e.spawn.along_path = 0.5;
        })
        .with_threads(threads);
        let mut log = Vec::new();
        for k in 0..40 {
            let a: Vec<[f32; 2]> = (0..5)
                .map(|i| [0.3, ((k * 5 + i) as f32 * 0.37).sin()])
                .collect();
            let outs = envs.step(&a);
            log.extend(
                outs.iter()
                    .map(|o| (o.reward.to_bits(), o.done, o.commanded)),
            );
            log.push((
                envs.obs
                    .iter()
                    .fold(0u32, |h, x| h.rotate_left(5) ^ x.to_bits()),
                false,
                [0.0; 2],
            ));
        }
        log
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(4));
}

#[test]
fn episodes_follow_the_task_settings() {
    let mut settings = TaskSettings::default();
    settings.randomization.row_spacing_m = [0.9, 0.9];
    settings.row_length_m = 9.0;
    settings.rewards.collision = -3.0;
    let mut rng = Pcg64::seed_from_u64(2);
    let mut env = Env::new(Task::UNDER_CANOPY, &training_grid(), &mut rng);
    env.set_settings(&settings);
    let mut obs = vec![0.0; env.obs_dim()];
    for _ in 0..5 {
        env.reset(&mut rng, &mut obs);
        let f = env.field().expect("grid task").settings();
        assert_eq!((f.row_spacing_m, f.row_length_m), (0.9, 9.0));
    }
    // Driving hard left into the row: the collision is paid at its configured weight, by name.
    let out = loop {
        let o = env.step([0.5, 2.0], &mut rng, &mut obs);
        if o.done {
            break o;
        }
    };
    assert!(out.collided, "{out:?}");
    assert_eq!(out.rewards.of(RewardTerm::Collision), -3.0);
    assert_eq!(out.reward, -3.0);
}

/// A task the registry does not have, added here and nowhere else: its spec (its waypoint
/// before its grid), its rules (a corridor entry, the goal past the row end, its waypoint that
/// goal in the robot frame, 3 s to get there), and the generic code takes it through: the
/// `--task` parsing and listing, its observation's layout, the environments' spawn, scan, grid
/// and steps, and the export's observation contract.
mod toy_task {
    use super::*;
    use phantom_core::world::GoalRegion;
    use phantom_policy::{NodeKind, ObservationPart, ObservationSpec, RouteSource, TaskSpec};

    static TOY: TaskSpec = TaskSpec {
        name: "toy_row_entry",
        cli_name: "toy-row-entry",
        help: "A test's task: into the row, its goal a waypoint",
        parts: &[ObservationPart::Waypoint, ObservationPart::Grid],
        node: NodeKind::GridPolicy,
        route: RouteSource::RowChange,
        required_inputs: &[],
        mirrored_right: false,
        bundled_model: "toy_row_entry",
        goal: "the toy's goal",
    };
    static WITH_TOY: [Task; 4] = [
        Task::WAYPOINT,
        Task::UNDER_CANOPY,
        Task::ROW_CHANGE,
        Task::new(&TOY),
    ];
    const TIME_LIMIT_S: f64 = 3.0;

    #[derive(Debug, Default)]
    struct ToyRules {
        goal: GoalRegion,
    }

    impl TaskRules for ToyRules {
        fn spawn(&mut self, scene: Scene<'_>, rng: &mut Pcg64) {
            let (field, k) = random_field(scene.settings, rng);
            place_near(scene.twin, field.corridor_entry(k, 0.5), 0.05, 0.05, rng);
            self.goal = field.end_of_row_goal(k, 0.5, 0.4);
            *scene.field = Some(field);
        }

        fn observe(&self, pose: Pose2, obs: &mut ObservationBuilder) {
            let (sin, cos) = pose.theta_rad.sin_cos();
            let (dx, dy) = (self.goal.x_m - pose.x_m, self.goal.y_m - pose.y_m);
            obs.set_waypoint([(cos * dx + sin * dy) as f32, (-sin * dx + cos * dy) as f32]);
        }

        fn judge(&mut self, step: &StepFacts, w: &RewardWeights, out: &mut RewardTerms) -> Ending {
            grid_task_ending(step, &self.goal, step.t_s >= TIME_LIMIT_S, w, out)
        }

        fn time_left(&self, t_s: f64) -> f64 {
            1.0 - t_s / TIME_LIMIT_S
        }
    }

    fn parse(list: &'static [Task], arg: &str) -> Option<Task> {
        clap::Command::new("t")
            .arg(
                clap::Arg::new("task")
                    .long("task")
                    .value_parser(Task::value_parser(list)),
            )
            .try_get_matches_from(["t", "--task", arg])
            .ok()?
            .get_one::<Task>("task")
            .copied()
    }

    #[test]
    fn a_toy_task_runs_through_the_generic_code() {
        let toy = Task::new(&TOY);
        assert!(!Task::ALL.contains(&toy));
        assert_eq!(toy, WITH_TOY[3]);
        assert_eq!(format!("{toy:?}"), "ToyRowEntry");
        // The command line: parsed and listed from the list it is given.
        assert_eq!(parse(&WITH_TOY, "toy-row-entry"), Some(toy));
        assert_eq!(parse(&WITH_TOY, "toy_row_entry"), Some(toy));
        assert_eq!(parse(&WITH_TOY, "row_change"), Some(Task::ROW_CHANGE));
        assert_eq!(parse(Task::ALL, "toy-row-entry"), None);
        let help = clap::Command::new("t")
            .arg(
                clap::Arg::new("task")
                    .long("task")
                    .value_parser(Task::value_parser(&WITH_TOY)),
            )
            .render_long_help()
            .to_string();
        assert!(help.contains("toy-row-entry: A test's task"), "{help}");
        assert_eq!(
            Task::parse_in(&WITH_TOY, "toy_row_entry"),
            Ok(toy),
            "the metadata spelling"
        );

        // Its observation: the waypoint first, as its spec says, then the grid.
        let grid = grid_geometry(&training_grid());
        let spec = ObservationSpec::new(toy, &grid, true);
        assert_eq!(spec.layout, "waypoint[2],grid[3x24x24],last_action[2]");
        assert_eq!(spec.len, 2 + grid.len() + 2);
        let (len, layout, units, contract_grid) = crate::export::obs_contract(toy, true, None);
        assert_eq!((len, layout, units), (spec.len, spec.layout, spec.units));
        assert_eq!(contract_grid, Some(grid));

        // Its environments: the world's field, scan and grid, the toy's waypoint and ending.
        let mut envs = VecEnv::with_rules(
            toy,
            || Box::<ToyRules>::default(),
            3,
            5,
            |e| e.set_conditioned(true),
        );
        assert_eq!(envs.obs_dim, spec.len);
        let b = envs.envs[0].observation_builder();
        assert_eq!(b.waypoint_index(), Some(0));
        assert_eq!(b.grid_range(), 2..2 + grid.len());
        assert_eq!(envs.envs[0].grid_observation_len(), grid.len());
        let first = &envs.obs[..spec.len];
        assert!(
            first[0] > 1.0,
            "the goal is ahead, past the row end: {first:?}"
        );
        assert!(
            first[2..2 + grid.len()].iter().any(|c| *c > 0.0),
            "the scan saw stems"
        );
        let mut ended = [false; 3];
        for _ in 0..(TIME_LIMIT_S / CONTROL_DT_S) as usize + 1 {
            let outs = envs.step(&[[0.5, 0.0]; 3]);
            for (e, o) in ended.iter_mut().zip(&outs) {
                *e |= o.done;
            }
            assert!(envs.obs.iter().all(|x| x.is_finite()));
        }
        assert_eq!(
            ended, [true; 3],
            "each episode ends by its goal, a stem or its time"
        );
    }
}

/// Every task of the registry trains: a task without rules would fail at `rules_of`.
#[test]
fn every_task_has_rules() {
    for &task in Task::ALL {
        assert_eq!(
            RULES.iter().filter(|(t, _)| *t == task).count(),
            1,
            "{task}"
        );
    }
    assert_eq!(RULES.len(), Task::ALL.len());
}
