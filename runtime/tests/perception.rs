//! The host's perception with one encoder per camera (the paper's "no shared ResNet"
//! ablation): each camera's features on the blackboard come from its own encoder and match
//! PyTorch, a camera may be encoded by two encoders (a selector's own beside the route's)
//! with each one's features kept apart, and a models directory whose heads cannot be fed is
//! refused by name.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tether_runtime::blackboard::Blackboard;
use tether_runtime::perception::Perception;
use tether_skill_api::{Image, SkillError};

#[derive(Deserialize)]
struct Fixture {
    cameras: Vec<String>,
    size: u32,
    pixels: Vec<u8>,
    features: Vec<f32>,
}

/// A seeded random policy with one encoder per wrist camera, exported with its PyTorch outputs.
fn separate_encoders_fixture(dir: &Path) -> Fixture {
    let training = Path::new(env!("CARGO_MANIFEST_DIR")).join("../training");
    let path = tether_inference::python::parity_fixture(
        &training,
        &["--config", "tiny", "--separate-encoders"],
        dir,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(path).expect("fixture.json");
    serde_json::from_str(&text).expect("fixture parses")
}

fn refresh(p: &mut Perception, fx: &Fixture) -> Result<Blackboard, SkillError> {
    refresh_counting(p, fx, &mut Vec::new())
}

/// As [`refresh`], recording each camera the host captured.
fn refresh_counting(
    p: &mut Perception,
    fx: &Fixture,
    captured: &mut Vec<String>,
) -> Result<Blackboard, SkillError> {
    let plane = (fx.size * fx.size * 3) as usize;
    let mut board = Blackboard::default();
    let mut capture = |camera: &str| -> Result<Image, SkillError> {
        captured.push(camera.to_string());
        let i = fx
            .cameras
            .iter()
            .position(|c| c == camera)
            .ok_or_else(|| SkillError::hardware(format!("no camera {camera}")))?;
        Ok(Image {
            width: fx.size,
            height: fx.size,
            data: fx.pixels[i * plane..(i + 1) * plane].to_vec(),
            camera: camera.to_string(),
            frame_id: 1,
            time: 0.0,
        })
    };
    p.refresh(&mut capture, &mut board)?;
    Ok(board)
}

#[test]
fn each_camera_is_encoded_by_its_own_encoder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fx = separate_encoders_fixture(dir.path());
    let mut p = Perception::load(dir.path(), 1).expect("models load");
    assert!(p.store().get("encoder_wrist45").is_ok() && p.store().get("encoder_wrist225").is_ok());
    let board = refresh(&mut p, &fx).expect("refresh");
    let dim = fx.features.len() / fx.cameras.len();
    for (i, cam) in fx.cameras.iter().enumerate() {
        let f = board.get(cam, Some(1)).expect("features published");
        let want = &fx.features[i * dim..(i + 1) * dim];
        let d = f
            .data
            .iter()
            .zip(want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        // PyTorch put each camera through its own encoder: a host that used one encoder for
        // both would miss here for the other camera.
        assert!(d < 1e-4, "{cam}: features differ from PyTorch by {d}");
    }
}

#[test]
fn a_head_whose_encoder_is_missing_or_does_not_encode_its_camera_is_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    separate_encoders_fixture(dir.path());
    let p = dir.path();
    let toml = p.join("encoder_wrist225.toml");
    let kept: PathBuf = p.join("kept.toml.off");
    std::fs::rename(&toml, &kept).expect("move");
    let e = Perception::load(p, 1)
        .err()
        .expect("missing encoder")
        .to_string();
    assert!(
        e.contains("route_head.toml")
            && e.contains("\"wrist225\"")
            && e.contains("encoder_wrist225"),
        "{e}"
    );
    std::fs::rename(&kept, &toml).expect("restore");

    // The head reads wrist225 from an encoder that encodes only wrist45.
    let head = p.join("route_head.toml");
    let text = std::fs::read_to_string(&head).expect("manifest");
    std::fs::write(
        &head,
        text.replace("\"encoder_wrist225\"", "\"encoder_wrist45\""),
    )
    .expect("write");
    let e = Perception::load(p, 1)
        .err()
        .expect("camera not encoded by the named encoder")
        .to_string();
    assert!(
        e.contains("\"wrist225\"") && e.contains("only \"encoder_wrist225\" encode it"),
        "{e}"
    );
}

#[test]
fn a_camera_encoded_by_two_encoders_is_captured_once_and_kept_apart() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fx = separate_encoders_fixture(dir.path());
    let p = dir.path();
    // A second encoder of wrist225 (another copy of wrist45's graph, so its features differ
    // from wrist225's own encoder's), as a selector's own encoder sits beside the route's.
    let text = std::fs::read_to_string(p.join("encoder_wrist45.toml")).expect("manifest");
    std::fs::write(
        p.join("encoder_other.toml"),
        text.replace("name = \"encoder_wrist45\"", "name = \"encoder_other\"")
            .replace(
                "cameras = [\n    \"wrist45\",\n]",
                "cameras = [\n    \"wrist225\",\n]",
            ),
    )
    .expect("write");
    let mut perception = Perception::load(p, 1).expect("two encoders of one camera load");
    let mut captured = Vec::new();
    let board = refresh_counting(&mut perception, &fx, &mut captured).expect("refresh");
    captured.sort();
    assert_eq!(
        captured,
        ["wrist225", "wrist45"],
        "each camera captured once"
    );
    let get = |enc: &str| {
        board
            .get_from(enc, "wrist225", Some(1))
            .expect("published")
            .data
    };
    let dim = fx.features.len() / fx.cameras.len();
    let i = fx
        .cameras
        .iter()
        .position(|c| c == "wrist225")
        .expect("wrist225");
    let own = &fx.features[i * dim..(i + 1) * dim];
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    assert!(
        diff(&get("encoder_wrist225"), own) < 1e-4,
        "the route head's encoder's features"
    );
    assert!(
        diff(&get("encoder_other"), own) > 1e-3,
        "the other encoder's features are its own, not overwritten by the first"
    );
    assert_eq!(
        board.get("wrist225", Some(1)).map(|f| f.data),
        Some(get("encoder_other")),
        "by camera alone: the first encoder by name"
    );
}
