//! What the loader refuses, and how: a contract mismatch names the field and both values; a
//! corrupt, truncated or mis-shaped file is a typed error, never a panic.

use phantom_policy::export::{self, GraphBuilder};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::mlp::{Activation, Mlp};
use phantom_policy::{keys, ContractError, Policy, PolicyError, Task, Variant};

fn lpc() -> Fixture {
    Fixture::new(Variant::Lpc, false, &FixtureSizes::small(), 11)
}

fn load(f: &Fixture, enc: &[u8], dec: &[u8]) -> Result<Policy, PolicyError> {
    Policy::from_bytes(enc, dec, &f.config)
}

fn mismatch_field(r: Result<Policy, PolicyError>) -> (&'static str, String, String, String) {
    let e = r.expect_err("expected a contract mismatch");
    let msg = e.to_string();
    match e {
        PolicyError::Contract {
            source:
                ContractError::Mismatch {
                    field,
                    model,
                    configured,
                },
            ..
        } => (field, model, configured, msg),
        other => panic!("expected a contract mismatch, got {other:?}"),
    }
}

#[test]
fn wrong_task_is_refused_naming_the_field_and_both_values() {
    let f = lpc();
    let mut cfg = f.config.clone();
    cfg.task = Task::ROW_CHANGE;
    let r = Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &cfg);
    let (field, model, configured, msg) = mismatch_field(r);
    assert_eq!(
        (field, model.as_str(), configured.as_str()),
        (keys::TASK, "under_canopy", "row_change")
    );
    assert!(
        msg.contains("phantom.task") && msg.contains("under_canopy") && msg.contains("row_change"),
        "{msg}"
    );
}

#[test]
fn each_configured_field_is_checked() {
    let f = lpc();
    type Edit = Box<dyn Fn(&mut phantom_policy::PolicyConfig)>;
    let cases: Vec<(&str, Edit)> = vec![
        (keys::VARIANT, Box::new(|c| c.variant = Variant::VqLpc)),
        (keys::CONDITIONED, Box::new(|c| c.conditioned = true)),
        (keys::OBS_DIM, Box::new(|c| c.obs_dim += 2)),
        (
            keys::OBS_LAYOUT,
            Box::new(|c| c.obs_layout = "grid[2x8x8],last_action[2]".into()),
        ),
        (
            keys::OBS_UNITS,
            Box::new(|c| c.obs_units = "grid:log_odds".into()),
        ),
        (
            keys::GRID_RESOLUTION_M,
            Box::new(|c| c.grid.as_mut().expect("grid").resolution_m = 0.05),
        ),
        (
            keys::GRID_CELLS_X,
            Box::new(|c| c.grid.as_mut().expect("grid").cells_x = 16),
        ),
        (
            keys::GRID_CELLS_Y,
            Box::new(|c| c.grid.as_mut().expect("grid").cells_y = 16),
        ),
        (
            keys::GRID_CHANNELS,
            Box::new(|c| c.grid.as_mut().expect("grid").channels = 3),
        ),
        ("phantom.grid", Box::new(|c| c.grid = None)),
        (
            keys::CONTROL_RATE_HZ,
            Box::new(|c| c.control_rate_hz = Some(20.0)),
        ),
        (
            keys::ACTION_SCALE,
            Box::new(|c| c.action_scale = Some([0.5, 1.5])),
        ),
    ];
    for (expected, edit) in cases {
        let mut cfg = f.config.clone();
        edit(&mut cfg);
        let r = Policy::from_bytes(&f.encoder_bytes(), &f.decoder_bytes(), &cfg);
        let (field, _, _, msg) = mismatch_field(r);
        assert_eq!(field, expected, "{msg}");
    }
}

#[test]
fn encoder_and_decoder_from_different_latent_spaces_are_refused() {
    let f = lpc();
    let mut other = f.clone();
    other.decoder_contract.latent_dim = Some(6);
    other.decoder = Mlp::random(&[6, 8, 2], Activation::Tanh, 1);
    match load(&f, &f.encoder_bytes(), &other.decoder_bytes()) {
        Err(PolicyError::Contract {
            source: ContractError::PairMismatch { field, .. },
            ..
        }) => {
            assert_eq!(field, keys::LATENT_DIM)
        }
        other => panic!("expected PairMismatch, got {other:?}"),
    }
    // Files swapped: the decoder given as the encoder.
    match load(&f, &f.decoder_bytes(), &f.encoder_bytes()) {
        Err(PolicyError::Contract {
            source: ContractError::WrongRole { .. },
            ..
        }) => {}
        other => panic!("expected WrongRole, got {other:?}"),
    }
}

#[test]
fn missing_or_malformed_metadata_is_a_typed_error() {
    let f = lpc();
    // No contract at all (a plain ONNX file).
    let mut g = GraphBuilder::new();
    let x = g.input_f32("obs", &[1, 128]);
    let y = g.mlp(&x, &f.encoder);
    g.output_f32(&y, "latent_mean", &[1, 4]);
    let bare = export::to_bytes(&g.build("bare"));
    assert!(matches!(
        load(&f, &bare, &f.decoder_bytes()),
        Err(PolicyError::Contract {
            source: ContractError::NoContract,
            ..
        })
    ));
    // A bad value.
    let mut model = export::encoder(&f.encoder, &f.encoder_contract);
    for e in &mut model.metadata_props {
        if e.key == keys::CONTROL_RATE_HZ {
            e.value = "fast".into();
        }
    }
    match load(&f, &export::to_bytes(&model), &f.decoder_bytes()) {
        Err(PolicyError::Contract {
            source: ContractError::BadValue { key, .. },
            ..
        }) => {
            assert_eq!(key, keys::CONTROL_RATE_HZ)
        }
        other => panic!("expected BadValue, got {other:?}"),
    }
    // A required key removed.
    let mut model = export::encoder(&f.encoder, &f.encoder_contract);
    model.metadata_props.retain(|e| e.key != keys::OBS_LAYOUT);
    match load(&f, &export::to_bytes(&model), &f.decoder_bytes()) {
        Err(PolicyError::Contract {
            source: ContractError::MissingKey { key, .. },
            ..
        }) => {
            assert_eq!(key, keys::OBS_LAYOUT)
        }
        other => panic!("expected MissingKey, got {other:?}"),
    }
}

#[test]
fn truncated_and_corrupt_files_are_typed_errors_never_panics() {
    let f = lpc();
    let good = f.encoder_bytes();
    let dec = f.decoder_bytes();
    // Every truncation point in the first 4 KiB, then coarser: none may panic or load.
    let cuts = (0..good.len().min(4096)).chain((4096..good.len()).step_by(997));
    for n in cuts {
        match load(&f, &good[..n], &dec) {
            Ok(_) => panic!("a file truncated to {n} of {} bytes loaded", good.len()),
            Err(
                PolicyError::Decode { .. }
                | PolicyError::Contract { .. }
                | PolicyError::Tensor { .. }
                | PolicyError::Tract { .. },
            ) => {}
            Err(e) => panic!("unexpected error kind for truncation at {n}: {e}"),
        }
    }
    // Garbage.
    let garbage: Vec<u8> = (0..5000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    assert!(load(&f, &garbage, &dec).is_err());
    // A missing file.
    let e = Policy::load(
        std::path::Path::new("/nonexistent/encoder.onnx"),
        std::path::Path::new("/x"),
        &f.config,
    )
    .expect_err("missing file");
    assert!(matches!(e, PolicyError::Io { .. }), "{e}");
    assert!(e.to_string().contains("/nonexistent/encoder.onnx"), "{e}");
}

#[test]
fn wrong_input_shape_is_a_typed_error_naming_the_tensor() {
    let f = lpc();
    // The file claims obs_dim 128 in its contract but its graph takes 100 values.
    let mut wrong = f.clone();
    wrong.encoder = Mlp::random(&[100, 32, 4], Activation::Elu { alpha: 1.0 }, 3);
    match load(&f, &wrong.encoder_bytes(), &f.decoder_bytes()) {
        Err(e @ PolicyError::Tensor { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("`obs`") && msg.contains("100") && msg.contains("128"),
                "{msg}"
            );
        }
        other => panic!("expected a Tensor error, got {other:?}"),
    }
    // Output width not the latent size.
    let mut wrong = f.clone();
    wrong.encoder = Mlp::random(&[128, 32, 5], Activation::Elu { alpha: 1.0 }, 3);
    match load(&f, &wrong.encoder_bytes(), &f.decoder_bytes()) {
        Err(e @ PolicyError::Tensor { .. }) => {
            assert!(e.to_string().contains("latent_mean"), "{e}")
        }
        other => panic!("expected a Tensor error, got {other:?}"),
    }
}

#[test]
fn step_checks_observation_length_and_finiteness() {
    let f = lpc();
    let mut p = load(&f, &f.encoder_bytes(), &f.decoder_bytes()).expect("load");
    assert!(matches!(
        p.step(&[0.0; 10], [0.0; 2]),
        Err(PolicyError::ObsLength {
            expected: 128,
            found: 10
        })
    ));
    let mut obs = vec![0.5; 128];
    obs[7] = f32::NAN;
    assert!(matches!(
        p.step(&obs, [0.0; 2]),
        Err(PolicyError::NonFinite {
            what: "observation",
            index: 7
        })
    ));
    obs[7] = 0.5;
    let out = p.step(&obs, [0.0; 2]).expect("step");
    assert!(out.v_m_s.is_finite() && out.omega_rad_s.is_finite());
    assert_eq!(p.control_rate_hz(), 10.0);
    assert_eq!(p.action_scale(), [1.0, 1.5]);
}
