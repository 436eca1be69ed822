//! Training and evaluation run the robot's command path: an evaluation episode in the twin
//! (the env's observation → the policy → `Env::step`) and the `under_canopy` node's pipeline
//! fed the same scans as Livox clouds give the same observations and the same commands, bit
//! for bit, every tick — for the bundled model and for a decoder conditioned on the last
//! command (whose observation ends with the command the safety filter let through).
use phantom_msgs::livox_cloud::{livox_cloud, LivoxPoint};
use phantom_msgs::{Header, Imu, Quaternion, Time};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};
use phantom_train::tasks::{grid_geometry, node_safety_settings, training_grid, Env, CONTROL_DT_S};
use rand::SeedableRng;
use rand_pcg::Pcg64;

const T0_NS: u64 = 1_700_000_000_000_000_000;

fn header(t_ns: u64) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: "livox_frame".into(),
    }
}

/// The node's settings for a model trained on the training grid, its safety the twin's.
fn node_settings(conditioned: bool) -> GridPolicySettings {
    let mut safety = node_safety_settings();
    // The node requires fresh clouds and IMU; both arrive every tick here.
    safety.required_inputs = GridPolicySettings::default().safety.required_inputs;
    GridPolicySettings {
        grid: training_grid(),
        safety,
        variant: "lpc".into(),
        conditioned,
        ..GridPolicySettings::default()
    }
}

/// Drives `episodes` evaluation episodes with `load()`'s policy and the node's pipeline with
/// another instance of it; returns the ticks compared.
fn compare(load: &dyn Fn(&GridPolicySettings) -> Policy, conditioned: bool, seed: u64) -> usize {
    let settings = node_settings(conditioned);
    let mut eval_policy = load(&settings);
    let mut pipeline =
        GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, load(&settings)).expect("pipeline");
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut env = Env::new(Task::UNDER_CANOPY, &training_grid(), &mut rng);
    env.set_conditioned(conditioned);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(&mut rng, &mut obs);
    let imu = Imu {
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
        ..Imu::default()
    };
    let mut moving = 0;
    for tick in 0..400u64 {
        let t_ns = T0_NS + tick * (CONTROL_DT_S * 1e9) as u64;
        let points: Vec<LivoxPoint> = env
            .points()
            .iter()
            .map(|p| LivoxPoint {
                x: p[0],
                y: p[1],
                z: p[2],
                intensity: 100.0,
                tag: 0,
                line: 0,
                timestamp: t_ns as f64,
            })
            .collect();
        let mut imu = imu.clone();
        imu.header = header(t_ns);
        pipeline.on_imu(&imu, t_ns).expect("imu");
        pipeline
            .on_cloud(&livox_cloud(header(t_ns), &points), t_ns)
            .expect("cloud");
        let (cycle, err) = pipeline.tick(t_ns);
        assert!(err.is_none(), "tick {tick}: {err:?}");
        // The evaluation's step: the env's observation and last command into the policy.
        let out = eval_policy
            .step(&obs, env.last_action())
            .expect("policy step");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(pipeline.observation()),
            bits(&obs),
            "tick {tick}: observations differ"
        );
        let step = env.step([out.v_m_s, out.omega_rad_s], &mut rng, &mut obs);
        let node_cmd = [cycle.cmd.v_m_s as f32, cycle.cmd.omega_rad_s as f32];
        assert_eq!(
            bits(&node_cmd),
            bits(&step.commanded),
            "tick {tick}: the node commands {node_cmd:?}, the twin was given {:?}",
            step.commanded
        );
        moving += usize::from(node_cmd[0].abs() > 0.05);
        if step.done {
            // The comparison covers one episode: the node's run does not reset.
            assert!(moving > 10, "the episode hardly moved ({moving} ticks)");
            return tick as usize + 1;
        }
    }
    assert!(moving > 10, "the episode hardly moved ({moving} ticks)");
    400
}

#[test]
fn an_evaluation_episode_and_the_node_compute_the_same_commands() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/under_canopy");
    let bundled = |s: &GridPolicySettings| {
        Policy::load(
            &models.join("encoder.onnx"),
            &models.join("decoder.onnx"),
            &s.policy_config(Task::UNDER_CANOPY).expect("config"),
        )
        .expect("the bundled under-canopy model")
    };
    let n = compare(&bundled, false, 11);
    println!("bundled under_canopy: {n} ticks identical");
    assert!(n >= 20, "{n} ticks");

    let mut sizes = FixtureSizes::realistic();
    sizes.grid = grid_geometry(&training_grid());
    let fixture = Fixture::new(Variant::Lpc, true, &sizes, 3);
    let dir = tempfile::tempdir().expect("tmp");
    std::fs::write(dir.path().join("encoder.onnx"), fixture.encoder_bytes()).expect("encoder");
    std::fs::write(dir.path().join("decoder.onnx"), fixture.decoder_bytes()).expect("decoder");
    let conditioned = |s: &GridPolicySettings| {
        Policy::load(
            &dir.path().join("encoder.onnx"),
            &dir.path().join("decoder.onnx"),
            &s.policy_config(Task::UNDER_CANOPY).expect("config"),
        )
        .expect("the conditioned fixture")
    };
    let n = compare(&conditioned, true, 12);
    println!("conditioned LPC fixture: {n} ticks identical");
    assert!(n >= 5, "{n} ticks");
}
