//! The same model and inputs through PyTorch (the training code) and through this crate's
//! ONNX Runtime path give the same outputs within 1e-4, and bad models give clear errors.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tether_inference::{batch_frames, Frame, ModelStore, NamedTensor};

#[derive(Deserialize)]
struct Fixture {
    cameras: Vec<String>,
    size: u32,
    pixels: Vec<u8>,
    z: f32,
    features: Vec<f32>,
    mean: Vec<f32>,
    log_std: Vec<f32>,
}

fn training_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../training")
}

/// Exports a seeded random policy with `python -m tether_train parity-fixture`.
fn fixture(dir: &Path, config: &str) -> Fixture {
    let path =
        tether_inference::python::parity_fixture(&training_dir(), &["--config", config], dir)
            .unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(path).expect("fixture.json");
    serde_json::from_str(&text).expect("fixture parses")
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn ort_matches_pytorch_within_1e4() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fx = fixture(dir.path(), "tiny");
    let store = ModelStore::load_dir(dir.path(), 1).expect("models load");
    let enc = store.encoder().expect("an encoder");
    let spec = enc.manifest.image.as_ref().expect("image spec");
    assert_eq!(spec.cameras, fx.cameras);
    let plane = (fx.size * fx.size * 3) as usize;
    let frames: Vec<Frame<'_>> = (0..fx.cameras.len())
        .map(|i| Frame {
            width: fx.size,
            height: fx.size,
            rgb: &fx.pixels[i * plane..(i + 1) * plane],
        })
        .collect();
    let input = batch_frames(enc.name(), "image", spec, &frames).expect("batch");
    let out = enc.run(&[input]).expect("encoder runs");
    let feats = &out[0];
    let d = max_diff(&feats.data, &fx.features);
    assert!(d < 1e-4, "encoder features differ by {d}");

    let head = store.get("route_head").expect("head");
    let dim = feats.shape[1] as usize;
    let mut inputs: Vec<NamedTensor> = fx
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| NamedTensor {
            name: format!("features_{c}"),
            shape: vec![1, dim as i64],
            data: feats.data[i * dim..(i + 1) * dim].to_vec(),
        })
        .collect();
    inputs.push(NamedTensor {
        name: "z".into(),
        shape: vec![1, 1],
        data: vec![fx.z],
    });
    let out = head.run(&inputs).expect("head runs");
    let d_mean = max_diff(&out[0].data, &fx.mean);
    let d_std = max_diff(&out[1].data, &fx.log_std);
    assert!(
        d_mean < 1e-4 && d_std < 1e-4,
        "head outputs differ: mean {d_mean}, log_std {d_std}"
    );

    // Inputs that do not fit are refused by name, not passed to ONNX Runtime.
    let e = head.run(&inputs[..1]).expect_err("missing z").to_string();
    assert!(e.contains("route_head") && e.contains("missing"), "{e}");
    let mut nan = inputs.clone();
    nan[0].data[0] = f32::NAN;
    assert!(head.run(&nan).expect_err("NaN").to_string().contains("NaN"));
}

#[test]
fn bad_models_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    fixture(dir.path(), "tiny");
    let p = dir.path();

    // A manifest that does not match the graph.
    let head = std::fs::read_to_string(p.join("route_head.toml")).expect("manifest");
    std::fs::write(
        p.join("route_head.toml"),
        head.replace("name = \"z\"", "name = \"height\""),
    )
    .expect("write");
    let e = ModelStore::load_dir(p, 1)
        .err()
        .expect("mismatch")
        .to_string();
    assert!(
        e.contains("route_head.toml") && e.contains("\"height\"") && e.contains("not in the graph"),
        "{e}"
    );
    std::fs::write(p.join("route_head.toml"), &head).expect("restore");

    // A corrupt graph.
    let onnx = std::fs::read(p.join("route_head.onnx")).expect("graph");
    std::fs::write(p.join("route_head.onnx"), &onnx[..onnx.len() / 3]).expect("truncate");
    let e = ModelStore::load_dir(p, 1)
        .err()
        .expect("corrupt")
        .to_string();
    assert!(
        e.contains("route_head.onnx") && e.contains("not a loadable ONNX model"),
        "{e}"
    );

    // A missing graph.
    std::fs::remove_file(p.join("route_head.onnx")).expect("remove");
    let e = ModelStore::load_dir(p, 1)
        .err()
        .expect("missing")
        .to_string();
    assert!(
        e.contains("route_head.onnx") && e.contains("missing"),
        "{e}"
    );
}
