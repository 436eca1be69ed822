//! Encoder + decoder step time at deployment size (3×64×64 grid → 256-256 → latent 8; decoder
//! 8 (+2) → 128-128 → 2), tract vs onnxruntime on the same files and inputs, in one run. The
//! onnxruntime side is `tests/python/ort_parity.py --bench` (single-threaded, batch 1, as tract).
//!
//! Run: `cargo bench -p phantom_policy --bench policy` (`PHANTOM_PYTHON` overrides the venv).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::time::Instant;

use phantom_policy::fixtures::{random_obs, Fixture, FixtureSizes};
use phantom_policy::{Policy, SplitMix64, Variant};
use serde_json::{json, Value};

const INPUTS: usize = 64;
const ITERS: usize = 2000;

fn repo() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    std::fs::canonicalize(&p).unwrap_or(p)
}

fn main() -> ExitCode {
    let Ok(dir) = tempfile::tempdir() else {
        eprintln!("cannot create a temp dir");
        return ExitCode::FAILURE;
    };
    let variants = [
        ("lpc", Variant::Lpc, false),
        ("vq_lpc_conditioned", Variant::VqLpc, true),
    ];
    let mut cases = vec![];
    let mut tract_us = vec![];
    for (name, variant, conditioned) in variants {
        let f = Fixture::new(variant, conditioned, &FixtureSizes::realistic(), 99);
        let enc = dir.path().join(format!("{name}_encoder.onnx"));
        let dec = dir.path().join(format!("{name}_decoder.onnx"));
        if std::fs::write(&enc, f.encoder_bytes()).is_err()
            || std::fs::write(&dec, f.decoder_bytes()).is_err()
        {
            eprintln!("cannot write models");
            return ExitCode::FAILURE;
        }
        let mut policy = match Policy::load(&enc, &dec, &f.config) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{name}: {e}");
                return ExitCode::FAILURE;
            }
        };
        let mut rng = SplitMix64::new(5);
        let obs: Vec<Vec<f32>> = (0..INPUTS)
            .map(|_| random_obs(&mut rng, &f.config))
            .collect();
        let last: Vec<[f32; 2]> = (0..INPUTS)
            .map(|_| [rng.uniform(-1.0, 1.0), rng.uniform(-1.5, 1.5)])
            .collect();
        for i in 0..100 {
            let _ = policy.step(&obs[i % INPUTS], last[i % INPUTS]);
        }
        let t0 = Instant::now();
        let mut sink = 0.0f32;
        for i in 0..ITERS {
            match policy.step(&obs[i % INPUTS], last[i % INPUTS]) {
                Ok(o) => sink += o.v_m_s,
                Err(e) => {
                    eprintln!("{name}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        let us = t0.elapsed().as_secs_f64() / ITERS as f64 * 1e6;
        std::hint::black_box(sink);
        tract_us.push(us);
        let write = |what: &str, rows: &mut dyn Iterator<Item = f32>| -> String {
            let p = dir.path().join(format!("{name}_{what}.f32"));
            let bytes: Vec<u8> = rows.flat_map(f32::to_le_bytes).collect();
            let _ = std::fs::File::create(&p).and_then(|mut f| f.write_all(&bytes));
            p.to_string_lossy().into_owned()
        };
        cases.push(json!({
            "name": name,
            "variant": variant.as_str(),
            "conditioned": conditioned,
            "action_scale": f.action_scale,
            "encoder": enc.to_string_lossy(),
            "decoder": dec.to_string_lossy(),
            "n": INPUTS,
            "iters": ITERS,
            "obs": write("obs", &mut obs.iter().flatten().copied()),
            "last_action": write("last", &mut last.iter().flatten().copied()),
        }));
    }
    let manifest = dir.path().join("bench.json");
    if std::fs::write(&manifest, json!({ "cases": cases }).to_string()).is_err() {
        eprintln!("cannot write manifest");
        return ExitCode::FAILURE;
    }
    let python = std::env::var_os("PHANTOM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"));
    let ort: Option<Value> = Command::new(&python)
        .arg(repo().join("tests/python/ort_parity.py"))
        .arg(&manifest)
        .arg("--bench")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| serde_json::from_slice(&o.stdout).ok());
    println!("policy step (encoder + decoder), grid 3x64x64 -> 256-256 -> latent 8; decoder -> 128-128 -> 2; batch 1, 1 thread, {ITERS} steps");
    for ((name, _, _), us) in variants.iter().zip(&tract_us) {
        let ort_us = ort
            .as_ref()
            .and_then(|v| v["cases"][name]["mean_step_us"].as_f64());
        match ort_us {
            Some(o) => println!(
                "  {name:<20} tract {us:8.1} us   onnxruntime {o:8.1} us   tract/ort = {:.2}",
                us / o
            ),
            None => println!(
                "  {name:<20} tract {us:8.1} us   onnxruntime: unavailable ({} failed)",
                python.display()
            ),
        }
    }
    if let Some(v) = &ort {
        println!(
            "  (onnxruntime {})",
            v["onnxruntime"].as_str().unwrap_or("?")
        );
    }
    ExitCode::SUCCESS
}
