//! The row-perception CNN's ONNX export (`row_geometry.onnx`: Reshape, Conv, Relu, Flatten,
//! Gemm) against the training network's forward pass: onnxruntime (`tests/python/
//! ort_row_cnn.py`, the venv of `tests/setup_python.sh`; `PHANTOM_PYTHON` overrides it) and
//! tract (`phantom_policy`'s runtime crate) on random grids, within 1e-4.
use std::io::Write;
use std::process::Command;

use phantom_train::perception::cnn::RowCnn;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use tract_onnx::prelude::*;

#[path = "../../tests/support/venv.rs"]
mod venv;
use venv::{python, repo};

const N: usize = 20;

#[test]
fn the_exported_cnn_computes_the_training_forward_in_onnxruntime_and_tract() {
    let mut rng = Pcg64::seed_from_u64(26);
    let net = RowCnn::new([3, 24, 24], &mut rng).expect("fits");
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("row_geometry.onnx");
    let bytes = net.to_onnx(&[("phantom.role".into(), "row_geometry".into())]);
    std::fs::write(&model, &bytes).expect("write");
    // Sparse 0/1 grids like the occupancy observation.
    let grids: Vec<Vec<f32>> = (0..N)
        .map(|_| {
            (0..1728)
                .map(|_| f32::from(u8::from(rng.random::<f32>() < 0.1)))
                .collect()
        })
        .collect();
    let want: Vec<[f64; 3]> = grids
        .iter()
        .map(|g| RowCnn::geometry(&net.predict(g, 1)))
        .collect();

    let inputs = dir.path().join("grids.f32");
    let mut f = std::fs::File::create(&inputs).expect("create");
    for g in &grids {
        for v in g {
            f.write_all(&v.to_le_bytes()).expect("write");
        }
    }
    drop(f);
    let out = Command::new(python())
        .arg(repo().join("tests/python/ort_row_cnn.py"))
        .arg(&model)
        .arg(&inputs)
        .arg(N.to_string())
        .arg("row_geometry")
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "ort_row_cnn.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let ort: Vec<Vec<f64>> = serde_json::from_value(v["outputs"].clone()).expect("outputs");

    let plan = tract_onnx::onnx()
        .model_for_read(&mut &bytes[..])
        .expect("tract reads it")
        .into_optimized()
        .expect("optimises")
        .into_runnable()
        .expect("runnable");
    let mut worst = [0.0f64; 2];
    for (k, g) in grids.iter().enumerate() {
        let x = Tensor::from_shape(&[1, 1728], g).expect("tensor");
        let y = plan.run(tvec!(x.into())).expect("tract runs");
        let t = y[0].to_plain_array_view::<f32>().expect("f32");
        let t: Vec<f32> = t.iter().copied().collect();
        assert_eq!(t.len(), 3);
        for j in 0..3 {
            worst[0] = worst[0].max((ort[k][j] - want[k][j]).abs());
            worst[1] = worst[1].max((f64::from(t[j]) - want[k][j]).abs());
        }
    }
    println!(
        "max |onnxruntime − training| {:.2e}, |tract − training| {:.2e}",
        worst[0], worst[1]
    );
    assert!(worst[0] < 1e-4 && worst[1] < 1e-4, "{worst:?}");
    // Not a trivially constant network: the outputs differ between grids.
    assert!(want.iter().any(|w| (w[0] - want[0][0]).abs() > 1e-4));
}
