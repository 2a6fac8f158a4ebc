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
    pub fn cameras(&self) -> &[String] {
        self.model
            .manifest
            .image
            .as_ref()
            .map(|i| i.cameras.as_slice())
            .unwrap_or_default()
    }

    /// Hands `frames` to the encoder thread (features of all of them in one call, one vector
    /// per frame) and returns at once, so that several encoders work on one world state side
    /// by side.
    pub fn submit(&self, frames: Vec<Image>) -> Result<Pending, String> {
        let (reply, answer) = bounded(1);
        let jobs = self.jobs.as_ref().ok_or("the encoder thread has stopped")?;
        jobs.send(Job { frames, reply })
            .map_err(|_| "the encoder thread has stopped".to_string())?;
        Ok(Pending { answer })
    }
}

/// Features on their way back from an encoder thread.
pub struct Pending {
    answer: Receiver<Result<Vec<Vec<f32>>, String>>,
}

impl Pending {
    /// Waits for the features, at most [`ENCODE_TIMEOUT`].
    pub fn wait(self) -> Result<Vec<Vec<f32>>, String> {
        self.answer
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

fn encoder_error(enc: &EncoderService, e: String) -> SkillError {
    SkillError::hardware(format!("encoder {}: {e}", enc.model.name()))
}

/// Checks that the blackboard will hold what every head reads: each camera of a head is
/// encoded by the encoder its manifest names (a camera may be encoded by several encoders:
/// the blackboard keeps each encoder's features apart).
fn check_features(store: &ModelStore) -> Result<(), InferenceError> {
    let mut encoded: std::collections::BTreeMap<&str, Vec<&str>> = Default::default();
    for enc in store.encoders() {
        for cam in enc.manifest.image.iter().flat_map(|i| i.cameras.iter()) {
            encoded.entry(cam).or_default().push(enc.name());
        }
    }
    for head in store.heads() {
        let Some(spec) = head.manifest.head.as_ref() else {
            continue;
        };
        for (i, cam) in spec.cameras.iter().enumerate() {
            let want = spec.encoder.for_camera(i).unwrap_or_default();
            let err = |reason: String| InferenceError::Manifest {
                path: head.manifest_path.clone(),
                reason,
            };
            match encoded.get(cam.as_str()) {
                Some(got) if got.contains(&want) => {}
                Some(got) => {
                    return Err(err(format!(
                    "[head] reads camera {cam:?} from encoder {want:?}, but only {} encode it; \
                         put the models of one training run together in one directory",
                    got.iter().map(|g| format!("{g:?}")).collect::<Vec<_>>().join(", ")
                )))
                }
                None => {
                    return Err(err(format!(
                        "[head] reads camera {cam:?} from encoder {want:?}, which is not in {} \
                         (loaded: {}); copy the encoder exported with this head next to it",
                        head.manifest_path
                            .parent()
                            .map(|p| p.display().to_string())
                            .unwrap_or_default(),
                        store.names().join(", ")
                    )))
                }
            }
        }
    }
    check_trained_encoders(store)
}

/// Checks that every selector head that records the encoder it was trained on (the SHA-256 of
/// its graph) reads that encoder: features of another encoder mean nothing to it.
fn check_trained_encoders(store: &ModelStore) -> Result<(), InferenceError> {
    use sha2::Digest;
    for head in store.heads() {
        let (Some(spec), Some(sel)) =
            (head.manifest.head.as_ref(), head.manifest.selector.as_ref())
        else {
            continue;
        };
        if sel.encoder_sha256.is_empty() {
            continue;
        }
        // One hash per encoder the head reads, however many cameras it reads through it.
        let mut names: Vec<&str> = (0..spec.cameras.len())
            .map(|i| spec.encoder.for_camera(i).unwrap_or_default())
            .collect();
        names.sort_unstable();
        names.dedup();
        for name in names {
            let Ok(enc) = store.get(name) else { continue };
            let bytes = std::fs::read(&enc.model_path).map_err(|e| InferenceError::Manifest {
                path: enc.model_path.clone(),
                reason: format!("cannot read the encoder graph: {e}"),
            })?;
            let got = format!("{:x}", sha2::Sha256::digest(&bytes));
            // The encoder trained with the head has a hash of its own.
            let own = !sel.own_encoder.is_empty() && name == sel.own_encoder;
            let want = if own {
                &sel.own_encoder_sha256
            } else {
                &sel.encoder_sha256
            };
            if &got != want {
                let what = if own {
                    "was trained together with an encoder"
                } else {
                    "was trained on the features of an encoder"
                };
                return Err(InferenceError::Manifest {
                    path: head.manifest_path.clone(),
                    reason: format!(
                        "this selector head {what} with SHA-256 {want}, \
                         but {} is {got}; retrain the head on this encoder (`python -m tether_train \
                         selector --encoder DIR`) or put it beside the encoder it was trained with",
                        enc.model_path.display()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Models plus the encoder services, shared by every episode of a run.
#[derive(Clone)]
pub struct Perception {
    store: ModelStore,
    /// One service per loaded encoder, by name; each publishes the features of its cameras.
    encoders: Vec<Arc<EncoderService>>,
}

impl Perception {
    /// Loads every model in `dir` (each with `threads` ONNX Runtime threads), checks that every
    /// head's features come from a loaded encoder of its cameras, and starts one encoder service
    /// per encoder.
    pub fn load(dir: &Path, threads: usize) -> Result<Self, InferenceError> {
        let store = ModelStore::load_dir(dir, threads)?;
        check_features(&store)?;
        let encoders = store
            .encoders()
            .map(|m| EncoderService::start(m.clone()).map(Arc::new))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { store, encoders })
    }

    /// The loaded models.
    pub fn store(&self) -> &ModelStore {
        &self.store
    }

    /// A copy for a new episode: same models and encoder thread.
    pub fn fork(&self) -> Self {
        self.clone()
    }

    /// Encodes every encoder's cameras and publishes the features (the host context calls it
    /// once per world state).
    pub fn refresh(
        &mut self,
        capture: &mut dyn FnMut(&str) -> Result<Image, SkillError>,
        board: &mut Blackboard,
    ) -> Result<(), SkillError> {
        // Every camera is captured once per world state, however many encoders read it, and
        // every encoder gets its frames before any is waited on: with one encoder per camera
        // they run side by side on their threads.
        let mut frames: std::collections::BTreeMap<&str, Image> = Default::default();
        let mut pending = Vec::with_capacity(self.encoders.len());
        for enc in &self.encoders {
            let mut batch = Vec::with_capacity(enc.cameras().len());
            for c in enc.cameras() {
                if !frames.contains_key(c.as_str()) {
                    frames.insert(c.as_str(), capture(c)?);
                }
                batch.extend(frames.get(c.as_str()).cloned());
            }
            let ids: Vec<(String, u64, f64)> = batch
                .iter()
                .map(|f| (f.camera.to_string(), f.frame_id, f.time))
                .collect();
            let job = enc.submit(batch).map_err(|e| encoder_error(enc, e))?;
            pending.push((enc, ids, job));
        }
        for (enc, ids, job) in pending {
            let feats = job.wait().map_err(|e| encoder_error(enc, e))?;
            for ((camera, id, time), f) in ids.into_iter().zip(feats) {
                board.publish(enc.model.name(), &camera, id, time, f);
            }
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

    /// The cameras whose features head `name` reads, each with the encoder that encodes it
    /// for this head, from its manifest's `[head]`.
    pub fn head_cameras(&self, name: &str) -> Result<Vec<(String, String)>, SkillError> {
        let model = self
            .store
            .get(name)
            .map_err(|e| SkillError::unavailable(e.to_string()))?;
        let head = model.manifest.head.as_ref().ok_or_else(|| {
            SkillError::config(format!(
                "{} has no [head] table: run it with infer, not infer_head",
                model.manifest_path.display()
            ))
        })?;
        Ok(head
            .cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let enc = head.encoder.for_camera(i).unwrap_or_default();
                (c.clone(), enc.to_string())
            })
            .collect())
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
