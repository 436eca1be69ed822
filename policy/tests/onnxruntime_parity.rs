//! Exported-model parity: tract (through `Policy::step`) against onnxruntime running the same
//! files, on 1,000 random inputs per variant, within 1e-5. The onnxruntime side is
//! `tests/python/ort_parity.py`, run with the venv that `tests/setup_python.sh` creates
//! (`PHANTOM_PYTHON` overrides its path).

use std::io::Write;
use std::path::Path;
use std::process::Command;

use phantom_policy::fixtures::{random_obs, Fixture, FixtureSizes};
use phantom_policy::{Policy, SplitMix64, Variant};
use serde_json::{json, Value};

#[path = "../../tests/support/venv.rs"]
mod venv;
use venv::{python, repo};

const N: usize = 1000;
const TOL: f64 = 1e-5;

fn write_f32(path: &Path, rows: &[Vec<f32>]) {
    let mut f = std::fs::File::create(path).expect("create");
    for r in rows {
        for v in r {
            f.write_all(&v.to_le_bytes()).expect("write");
        }
    }
}

fn case(dir: &Path, name: &str, variant: Variant, conditioned: bool, seed: u64) -> Value {
    let f = Fixture::new(variant, conditioned, &FixtureSizes::small(), seed);
    let enc = dir.join(format!("{name}_encoder.onnx"));
    let dec = dir.join(format!("{name}_decoder.onnx"));
    std::fs::write(&enc, f.encoder_bytes()).expect("write encoder");
    let mut policy = if variant == Variant::Direct {
        Policy::load_single(&enc, &f.config)
    } else {
        std::fs::write(&dec, f.decoder_bytes()).expect("write decoder");
        Policy::load(&enc, &dec, &f.config)
    }
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut rng = SplitMix64::new(seed ^ 0xA5A5);
    let (mut obs, mut last, mut cmd, mut lat, mut head, mut idx) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..N {
        let o = random_obs(&mut rng, &f.config);
        let l = vec![rng.uniform(-1.0, 1.0), rng.uniform(-1.5, 1.5)];
        let out = policy.step(&o, [l[0], l[1]]).expect("step");
        cmd.push(vec![out.v_m_s, out.omega_rad_s]);
        lat.push(policy.latent().to_vec());
        head.push(if variant == Variant::VqLpc {
            policy.logits().to_vec()
        } else {
            policy.latent().to_vec()
        });
        idx.push(out.code_index.map_or(-1, |k| k as i64));
        obs.push(o);
        last.push(l);
    }
    let file = |what: &str, rows: &[Vec<f32>]| {
        let p = dir.join(format!("{name}_{what}.f32"));
        write_f32(&p, rows);
        p.to_string_lossy().into_owned()
    };
    json!({
        "name": name,
        "variant": variant.as_str(),
        "conditioned": conditioned,
        "action_scale": f.action_scale,
        "encoder": enc.to_string_lossy(),
        "decoder": dec.to_string_lossy(),
        "n": N,
        "obs": file("obs", &obs),
        "last_action": file("last", &last),
        "tract_cmd": file("cmd", &cmd),
        "latent_dim": lat[0].len(),
        "tract_latent": file("latent", &lat),
        "head_dim": head[0].len(),
        "tract_head": file("head", &head),
        "tract_index": idx,
    })
}

#[test]
fn tract_equals_onnxruntime_on_1000_random_inputs_per_variant() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = vec![
        case(dir.path(), "lpc", Variant::Lpc, false, 1),
        case(dir.path(), "lpc_conditioned", Variant::Lpc, true, 2),
        case(dir.path(), "vq_lpc", Variant::VqLpc, false, 3),
        case(dir.path(), "vq_lpc_conditioned", Variant::VqLpc, true, 4),
        case(dir.path(), "direct", Variant::Direct, false, 5),
    ];
    let manifest = dir.path().join("manifest.json");
    std::fs::write(
        &manifest,
        serde_json::to_vec(&json!({ "cases": cases })).expect("json"),
    )
    .expect("write");
    let out = Command::new(python())
        .arg(repo().join("tests/python/ort_parity.py"))
        .arg(&manifest)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "ort_parity.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let result: Value = serde_json::from_slice(&out.stdout).expect("python prints JSON");
    eprintln!("{result}");
    for (name, r) in result["cases"].as_object().expect("cases") {
        assert_eq!(r["n"].as_u64(), Some(N as u64), "{name}");
        assert_eq!(
            r["index_mismatches"].as_u64(),
            Some(0),
            "{name}: codeword choices differ"
        );
        for key in ["max_abs_cmd", "max_abs_latent", "max_abs_head"] {
            let d = r[key].as_f64().expect("number");
            assert!(d <= TOL, "{name}: {key} = {d:e} > {TOL:e}");
        }
    }
    assert_eq!(result["cases"].as_object().map(|m| m.len()), Some(5));
}
