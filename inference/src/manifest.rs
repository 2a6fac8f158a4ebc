//! The model manifest: a TOML file next to each `.onnx` graph saying what the graph expects,
//! how its images are normalised, which cameras it reads and where it came from.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::InferenceError;

/// What kind of graph a manifest describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Images to features (the blackboard's producer).
    Encoder,
    /// Wrist features and z to a tanh-Gaussian over the 4-D twist.
    RouteHead,
    /// Features and primitive history to primitive logits.
    SelectorHead,
    /// End-to-end images to twist and gripper.
    FlatBc,
}

/// Identity and provenance of a model.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInfo {
    /// Name plugins ask for (`route_head`, `encoder`).
    pub name: String,
    /// What the graph does.
    pub kind: ModelKind,
    /// The `.onnx` file, relative to the manifest.
    pub file: String,
    /// Version of the model (bumped at each export of a new training run).
    pub version: u32,
    /// The dataset it was trained on.
    #[serde(default)]
    pub dataset: String,
    /// The command that trained it.
    #[serde(default)]
    pub trained_with: String,
    /// The training configuration's name (`paper`, `cpu`).
    #[serde(default)]
    pub config: String,
}

/// One graph input or output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    /// The graph's name for it.
    pub name: String,
    /// Dimensions; -1 for a free one (the batch).
    pub shape: Vec<i64>,
}

/// How an encoder's images are prepared: RGB8 HWC to float NCHW.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSpec {
    /// Cameras whose frames this encoder encodes, in batch order.
    pub cameras: Vec<String>,
    /// Input height (pixels).
    pub height: u32,
    /// Input width (pixels).
    pub width: u32,
    /// Multiplier of the 0-255 bytes (1/255 in the paper's code).
    pub scale: f32,
    /// Per-channel mean subtracted after scaling.
    #[serde(default)]
    pub mean: [f32; 3],
    /// Per-channel divisor after the mean.
    #[serde(default = "ones")]
    pub std: [f32; 3],
}

fn ones() -> [f32; 3] {
    [1.0; 3]
}

/// Which encoder produced a head's features: one for every camera, or one per camera.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EncoderRef {
    /// One encoder for every camera (`encoder = "encoder"`).
    Shared(String),
    /// One encoder per camera, in the order of `cameras` (`encoder = ["a", "b"]`).
    PerCamera(Vec<String>),
}

impl EncoderRef {
    /// The encoder of the `i`-th camera.
    pub fn for_camera(&self, i: usize) -> Option<&str> {
        match self {
            Self::Shared(name) => Some(name),
            Self::PerCamera(names) => names.get(i).map(String::as_str),
        }
    }
}

/// What a policy head reads and how its actions scale back to physical units.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadSpec {
    /// The encoder whose features it reads (one name, or one per camera).
    pub encoder: EncoderRef,
    /// Cameras whose features it reads, in the order of its feature inputs.
    pub cameras: Vec<String>,
    /// Physical units of one normalised action unit (m/s for vx, vy, vz; rad/s for wz).
    #[serde(default)]
    pub action_scale: Vec<f64>,
}

/// What a selector head's inputs and outputs mean.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectorSpec {
    /// Primitive names in the order of the logits (token = index + 1; 0 is padding).
    pub vocabulary: Vec<String>,
    /// Primitive tokens of the history input.
    pub history_length: usize,
    /// Whether the head reads the history (false: the no-history ablation).
    #[serde(default = "yes")]
    pub history_uses: bool,
    /// How the tokens are laid out, in words.
    #[serde(default)]
    pub tokens: String,
    /// How the `history_outcome` input's tokens read, in words (heads trained with
    /// `--outcomes`; empty otherwise).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub outcome_tokens: String,
    /// SHA-256 of the encoder graph whose features it was trained on.
    #[serde(default)]
    pub encoder_sha256: String,
    /// Where that encoder was read from at training time.
    #[serde(default)]
    pub encoder_dir: String,
    /// The encoder trained with this head, if any (`--own-encoder`: the cameras it encodes
    /// are read from it, the rest from the frozen encoder of `encoder_sha256`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub own_encoder: String,
    /// SHA-256 of `own_encoder`'s graph.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub own_encoder_sha256: String,
}

fn yes() -> bool {
    true
}

/// A model manifest, as read from `<name>.toml`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Identity and provenance.
    pub model: ModelInfo,
    /// Graph inputs.
    pub inputs: Vec<TensorSpec>,
    /// Graph outputs.
    pub outputs: Vec<TensorSpec>,
    /// Image preparation (encoders).
    #[serde(default)]
    pub image: Option<ImageSpec>,
    /// Inputs and action scale (heads).
    #[serde(default)]
    pub head: Option<HeadSpec>,
    /// Vocabulary and history (selector heads).
    #[serde(default)]
    pub selector: Option<SelectorSpec>,
}

impl Manifest {
    /// Reads and checks the manifest at `path`.
    pub fn load(path: &Path) -> Result<Self, InferenceError> {
        let err = |reason: String| InferenceError::Manifest {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let m: Manifest = toml::from_str(&text).map_err(|e| {
            let at = e
                .span()
                .map(|s| {
                    let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                    format!("line {line}: ")
                })
                .unwrap_or_default();
            err(format!("{at}{}", e.message()))
        })?;
        m.check().map_err(err)?;
        Ok(m)
    }

    /// The `.onnx` file of the manifest at `manifest_path`.
    pub fn model_path(&self, manifest_path: &Path) -> PathBuf {
        manifest_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&self.model.file)
    }

    fn check(&self) -> Result<(), String> {
        if self.inputs.is_empty() || self.outputs.is_empty() {
            return Err("a model needs at least one input and one output".into());
        }
        match self.model.kind {
            ModelKind::Encoder => {
                let im = self
                    .image
                    .as_ref()
                    .ok_or("an encoder needs an [image] table (cameras, height, width, scale)")?;
                if im.cameras.is_empty() {
                    return Err("[image] cameras is empty".into());
                }
                if self.inputs.len() != 1 || self.inputs[0].shape.len() != 4 {
                    return Err("an encoder takes one NCHW image input".into());
                }
            }
            ModelKind::RouteHead | ModelKind::SelectorHead | ModelKind::FlatBc => {
                let h = self
                    .head
                    .as_ref()
                    .ok_or("a head needs a [head] table (encoder, cameras)")?;
                if let EncoderRef::PerCamera(names) = &h.encoder {
                    if names.len() != h.cameras.len() {
                        return Err(format!(
                            "[head] encoder names {} encoders for {} cameras; give one per camera, or one name for all",
                            names.len(),
                            h.cameras.len()
                        ));
                    }
                }
            }
        }
        if self.model.kind == ModelKind::SelectorHead {
            let s = self
                .selector
                .as_ref()
                .ok_or("a selector head needs a [selector] table (vocabulary, history_length)")?;
            if s.vocabulary.is_empty() || s.history_length == 0 {
                return Err(
                    "[selector] needs a vocabulary and a history length of at least 1".into(),
                );
            }
            if !self
                .outputs
                .iter()
                .any(|o| o.shape.last() == Some(&(s.vocabulary.len() as i64)))
            {
                return Err(format!(
                    "[selector] names {} primitives but no output has that many logits",
                    s.vocabulary.len()
                ));
            }
        }
        if self.model.kind == ModelKind::RouteHead {
            let h = self.head.as_ref().ok_or("missing [head]")?;
            if h.action_scale.len() != 4 {
                return Err(format!(
                    "[head] action_scale has {} entries; a route head needs 4 (vx, vy, vz, wz)",
                    h.action_scale.len()
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = r#"
[model]
name = "route_head"
kind = "route_head"
file = "route_head.onnx"
version = 1

[[inputs]]
name = "z"
shape = [-1, 1]

[[outputs]]
name = "mean"
shape = [-1, 4]

[head]
encoder = "encoder"
cameras = ["wrist45", "wrist225"]
action_scale = [0.05, 0.05, 0.05, 0.5]
"#;

    #[test]
    fn reads_a_head_manifest() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("route_head.toml");
        std::fs::write(&p, HEAD).expect("write");
        let m = Manifest::load(&p).expect("valid");
        assert_eq!(m.model.kind, ModelKind::RouteHead);
        assert_eq!(m.model_path(&p), dir.path().join("route_head.onnx"));
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, HEAD.replace("version = 1", "version = \"one\"")).expect("write");
        let e = Manifest::load(&p).expect_err("bad version").to_string();
        assert!(e.contains("bad.toml") && e.contains("line 6"), "{e}");
        std::fs::write(
            &p,
            HEAD.replace(
                "action_scale = [0.05, 0.05, 0.05, 0.5]",
                "action_scale = [1.0]",
            ),
        )
        .expect("write");
        let e = Manifest::load(&p).expect_err("short scale").to_string();
        assert!(e.contains("needs 4"), "{e}");
    }

    #[test]
    fn a_head_names_one_encoder_or_one_per_camera() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("route_head.toml");
        let per_camera = HEAD.replace(
            "encoder = \"encoder\"",
            "encoder = [\"encoder_wrist45\", \"encoder_wrist225\"]",
        );
        std::fs::write(&p, &per_camera).expect("write");
        let m = Manifest::load(&p).expect("valid");
        let h = m.head.expect("head");
        assert_eq!(h.encoder.for_camera(1), Some("encoder_wrist225"));
        assert_eq!(h.encoder.for_camera(2), None);
        std::fs::write(&p, HEAD).expect("write");
        let h = Manifest::load(&p).expect("valid").head.expect("head");
        assert_eq!(h.encoder.for_camera(1), Some("encoder"));
        std::fs::write(&p, per_camera.replace(", \"encoder_wrist225\"]", "]")).expect("write");
        let e = Manifest::load(&p).expect_err("one short").to_string();
        assert!(e.contains("1 encoders for 2 cameras"), "{e}");
    }
}
