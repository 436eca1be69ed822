//! Determinism of the vectorized simulator, and agreement with the single twin.
use phantom_core::twin::Twin;

use super::*;

fn sim(threads: usize, seed: u64, lidar: bool) -> VecSim {
    VecSim::new(
        VecSimSettings {
            envs: 7,
            threads,
            seed,
            field_pool: 3,
            lidar,
            grid: true,
        },
        &TwinParams::default(),
        &DomainRandomization {
            impulse_rate_hz: 5.0,
            ..DomainRandomization::default()
        },
        &FieldSettings {
            row_length_m: 4.0,
            obstacles: phantom_core::world::ObstacleSettings {
                count: 2,
                ..Default::default()
            },
            ..FieldSettings::default()
        },
        &LidarSettings {
            dropout_probability: 0.05,
            ..LidarSettings::default()
        },
        &GridSettings::default(),
    )
    .expect("valid settings")
}

fn cmds(n: usize, k: usize) -> Vec<TwinInput> {
    (0..n)
        .map(|i| TwinInput::new(0.5 + 0.05 * i as f64, ((k + i) as f64 * 0.1).sin()))
        .collect()
}

/// Everything observable: states, collision flags, scans, grid counts.
type Record = (Vec<TwinState>, Vec<bool>, Vec<Vec<[f32; 3]>>, Vec<Vec<u16>>);

/// Everything observable, bit for bit.
fn record(s: &VecSim) -> Record {
    let n = s.envs();
    (
        (0..n).filter_map(|i| s.state(i)).collect(),
        (0..n).filter_map(|i| s.collided(i)).collect(),
        (0..n)
            .filter_map(|i| s.points(i).map(<[_]>::to_vec))
            .collect(),
        (0..n)
            .filter_map(|i| s.grid(i).map(|g| g.counts().to_vec()))
            .collect(),
    )
}

#[test]
fn one_and_several_threads_are_bit_identical() {
    let mut runs: Vec<VecSim> = [1, 2, 3].map(|t| sim(t, 42, true)).into();
    for k in 0..30 {
        for s in &mut runs {
            s.step(&cmds(7, k)).expect("step");
        }
        let r0 = record(&runs[0]);
        assert!(r0.2.iter().any(|p| !p.is_empty()), "scans have points");
        for s in &runs[1..] {
            assert_eq!(record(s), r0, "step {k}");
        }
    }
}

#[test]
fn same_seed_same_run_other_seed_differs() {
    let (mut a, mut b, mut c) = (sim(2, 1, false), sim(2, 1, false), sim(2, 2, false));
    for k in 0..20 {
        for s in [&mut a, &mut b, &mut c] {
            s.step(&cmds(7, k)).expect("step");
        }
    }
    assert_eq!(record(&a), record(&b));
    assert_ne!(record(&a).0, record(&c).0);
}

/// Without impulses, an environment follows exactly the single twin with the same effects.
#[test]
fn matches_the_single_twin() {
    let mut s = VecSim::new(
        VecSimSettings {
            envs: 3,
            ..VecSimSettings::default()
        },
        &TwinParams::default(),
        &DomainRandomization {
            impulse_rate_hz: 0.0,
            ..DomainRandomization::default()
        },
        &FieldSettings::default(),
        &LidarSettings::default(),
        &GridSettings::default(),
    )
    .expect("valid");
    let mut twin = Twin::from_effects(s.aux[1].effects.clone());
    twin.set_state(s.state(1).expect("env 1"));
    for k in 0..50 {
        let c = cmds(3, k);
        s.step(&c).expect("step");
        assert_eq!(&twin.step(c[1], 0.02), &s.state(1).expect("env 1"));
    }
}

#[test]
fn bad_settings_and_command_count_are_errors() {
    let mut s = sim(1, 0, false);
    assert!(matches!(
        s.step(&cmds(3, 0)),
        Err(SimError::CommandCount { envs: 7, found: 3 })
    ));
    let r = VecSim::new(
        VecSimSettings {
            threads: 0,
            ..VecSimSettings::default()
        },
        &TwinParams::default(),
        &DomainRandomization::default(),
        &FieldSettings::default(),
        &LidarSettings::default(),
        &GridSettings::default(),
    );
    assert!(matches!(r, Err(SimError::Settings(e)) if e.field == "threads"));
}

/// Driving straight into the rows' side eventually collides.
#[test]
fn collision_is_reported() {
    let mut s = sim(1, 3, false);
    let spin: Vec<TwinInput> = (0..7).map(|_| TwinInput::new(0.8, 2.0)).collect();
    let mut any = false;
    for _ in 0..300 {
        s.step(&spin).expect("step");
        any |= (0..7).any(|i| s.collided(i) == Some(true));
    }
    assert!(any);
}

#[test]
fn a_restored_snapshot_continues_as_the_original() {
    let mut a = sim(2, 11, false);
    for k in 0..40 {
        a.step(&cmds(7, k)).expect("step");
    }
    a.reset(3).expect("reset");
    // Through JSON, as a checkpoint stores it.
    let text = serde_json::to_string(&a.snapshot().expect("snapshot")).expect("to json");
    let mut b = sim(1, 11, false);
    b.restore(serde_json::from_str(&text).expect("from json"))
        .expect("restore");
    for k in 40..120 {
        a.step(&cmds(7, k)).expect("step");
        b.step(&cmds(7, k)).expect("step");
        if k % 30 == 0 {
            a.reset(k % 7).expect("reset");
            b.reset(k % 7).expect("reset");
        }
    }
    assert_eq!(a.soa, b.soa);
    assert_eq!(a.steps(), b.steps());
    // What a snapshot cannot hold is refused, not lost.
    assert!(matches!(
        sim(1, 11, true).snapshot(),
        Err(SimError::Snapshot(_))
    ));
    let mut c = sim(1, 11, false);
    let wrong = sim(1, 11, false);
    let mut s = wrong.snapshot().expect("snapshot");
    s.envs.pop();
    assert!(matches!(c.restore(s), Err(SimError::Snapshot(_))));
}
