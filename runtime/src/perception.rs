//! The host's perception: the loaded models, and the encoder service that turns each new
//! camera frame a model needs into features on the blackboard, on its own thread.

use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender};
use tether_inference::{batch_frames, Frame, InferenceError, Model, ModelStore, NamedTensor};
use tether_skill_api::{Image, SkillError, Tensor};

use crate::blackboard::Blackboard;

/// How long the scheduler waits for the features of a frame before giving up.
pub const ENCODE_TIMEOUT: Duration = Duration::from_secs(10);

struct Job {
    frames: Vec<Image>,
    reply: Sender<Result<Vec<Vec<f32>>, String>>,
}

/// The encoder on its own thread: frame sets in over a bounded channel, features back.
pub struct EncoderService {
    model: Arc<Model>,
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
}

impl EncoderService {
    /// Starts the thread for `model` (an encoder).
    pub fn start(model: Arc<Model>) -> Result<Self, InferenceError> {
        let (tx, rx): (Sender<Job>, Receiver<Job>) = bounded(2);
        let m = model.clone();
        let thread = std::thread::Builder::new()
            .name("tether-encoder".into())
            .spawn(move || {
                for job in rx {
                    let _ = job.reply.send(encode(&m, &job.frames));
                }
            })
            .map_err(|e| InferenceError::Run {
                model: model.name().to_string(),
                reason: format!("cannot start the encoder thread: {e}"),
            })?;
        Ok(Self {
            model,
            jobs: Some(tx),
            thread: Some(thread),
        })
    }

    /// The cameras it encodes, in batch order.
    pub fn cameras(&self) -> Vec<String> {
        self.model
            .manifest
            .image
            .as_ref()
            .map(|i| i.cameras.clone())
            .unwrap_or_default()
    }

    /// Features of `frames` (one vector per frame), computed in one call on the encoder thread.
    pub fn encode(&self, frames: Vec<Image>) -> Result<Vec<Vec<f32>>, String> {
        let (reply, answer) = bounded(1);
        let jobs = self.jobs.as_ref().ok_or("the encoder thread has stopped")?;
        jobs.send(Job { frames, reply })
            .map_err(|_| "the encoder thread has stopped".to_string())?;
        answer
            .recv_timeout(ENCODE_TIMEOUT)
            .map_err(|_| format!("no features within {} s", ENCODE_TIMEOUT.as_secs()))?
    }
}

impl Drop for EncoderService {
    fn drop(&mut self) {
        self.jobs.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Borrowed views of camera images, as the encoder's batching takes them.
pub fn frame_views(images: &[Image]) -> Vec<Frame<'_>> {
    images
        .iter()
        .map(|f| Frame {
            width: f.width,
            height: f.height,
            rgb: f.data.as_slice(),
        })
        .collect()
}

fn encode(model: &Model, frames: &[Image]) -> Result<Vec<Vec<f32>>, String> {
    let spec = model
        .manifest
        .image
        .as_ref()
        .ok_or_else(|| format!("{} has no [image] table", model.manifest_path.display()))?;
    let input = &model.manifest.inputs[0].name;
    let views = frame_views(frames);
    let batch = batch_frames(model.name(), input, spec, &views).map_err(|e| e.to_string())?;
    let out = model.run(&[batch]).map_err(|e| e.to_string())?;
    let feats = &out[0];
    let n = frames.len().max(1);
    let dim = feats.data.len() / n;
    Ok(feats.data.chunks(dim.max(1)).map(|c| c.to_vec()).collect())
}

/// Models plus the encoder service, shared by every episode of a run.
#[derive(Clone)]
pub struct Perception {
    store: ModelStore,
    encoder: Option<Arc<EncoderService>>,
    cameras: Vec<String>,
}

impl Perception {
    /// Loads every model in `dir` (each with `threads` ONNX Runtime threads) and starts the
    /// encoder service if one of them is an encoder.
    pub fn load(dir: &Path, threads: usize) -> Result<Self, InferenceError> {
        let store = ModelStore::load_dir(dir, threads)?;
        let encoder = match store.encoder() {
            Some(m) => Some(Arc::new(EncoderService::start(m.clone())?)),
            None => None,
        };
        let cameras = encoder.as_ref().map(|e| e.cameras()).unwrap_or_default();
        Ok(Self {
            store,
            encoder,
            cameras,
        })
    }

    /// The loaded models.
    pub fn store(&self) -> &ModelStore {
        &self.store
    }

    /// A copy for a new episode: same models and encoder thread.
    pub fn fork(&self) -> Self {
        self.clone()
    }

    /// Encodes the encoder's cameras and publishes the features (the host context calls it
    /// once per world state).
    pub fn refresh(
        &mut self,
        capture: &mut dyn FnMut(&str) -> Result<Image, SkillError>,
        board: &mut Blackboard,
    ) -> Result<(), SkillError> {
        let Some(enc) = &self.encoder else {
            return Ok(());
        };
        let frames = self
            .cameras
            .iter()
            .map(|c| capture(c))
            .collect::<Result<Vec<_>, _>>()?;
        let ids: Vec<(String, u64)> = frames
            .iter()
            .map(|f| (f.camera.to_string(), f.frame_id))
            .collect();
        let feats = enc
            .encode(frames)
            .map_err(|e| SkillError::hardware(format!("encoder: {e}")))?;
        for ((camera, id), f) in ids.into_iter().zip(feats) {
            board.publish(&camera, id, f);
        }
        Ok(())
    }

    /// The manifest of model `name` as TOML text, for plugins.
    pub fn manifest_toml(&self, name: &str) -> Result<String, SkillError> {
        let model = self
            .store
            .get(name)
            .map_err(|e| SkillError::unavailable(e.to_string()))?;
        toml::to_string(&model.manifest).map_err(|e| SkillError::other(e.to_string()))
    }

    /// The cameras whose features head `name` reads, from its manifest's `[head]`.
    pub fn head_cameras(&self, name: &str) -> Result<Vec<String>, SkillError> {
        let model = self
            .store
            .get(name)
            .map_err(|e| SkillError::unavailable(e.to_string()))?;
        model
            .manifest
            .head
            .as_ref()
            .map(|h| h.cameras.clone())
            .ok_or_else(|| {
                SkillError::config(format!(
                    "{} has no [head] table: run it with infer, not infer_head",
                    model.manifest_path.display()
                ))
            })
    }

    /// Runs model `name` for a plugin.
    pub fn infer(&self, name: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        let model = self
            .store
            .get(name)
            .map_err(|e| SkillError::unavailable(e.to_string()))?;
        let inputs: Vec<NamedTensor> = inputs
            .into_iter()
            .map(|t| NamedTensor {
                name: t.name.to_string(),
                shape: t.shape,
                data: t.data,
            })
            .collect();
        let out = model
            .run(&inputs)
            .map_err(|e| SkillError::other(e.to_string()))?;
        Ok(out
            .into_iter()
            .map(|t| Tensor::new(&t.name, &t.shape, t.data))
            .collect())
    }
}
