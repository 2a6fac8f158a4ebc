//! ONNX Runtime for tether: one environment per process, models described by a manifest next
//! to each `.onnx` file, and a store of loaded models the host runs for plugins.
//!
//! The ONNX Runtime shared library is loaded at run time (`ort`'s `load-dynamic`): the one in
//! the `onnxruntime` Python wheel is found for the user, so that the host and the training
//! code use the same build.

pub mod environment;
pub mod image;
pub mod manifest;
pub mod model;
pub mod python;
pub mod store;

pub use environment::{environment, find_library};
pub use image::{batch_frames, Frame};
pub use manifest::{EncoderRef, HeadSpec, ImageSpec, Manifest, ModelKind, TensorSpec};
pub use model::{Model, NamedTensor};
pub use store::ModelStore;

use std::path::PathBuf;

/// Why a model could not be loaded or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InferenceError {
    /// No ONNX Runtime library was found.
    #[error("ONNX Runtime not found: {0}. Install it with `pip install -r training/requirements.txt` (the onnxruntime wheel carries the library), or set ORT_DYLIB_PATH to libonnxruntime.so")]
    RuntimeMissing(String),
    /// The library was found but could not be loaded or is too old.
    #[error("ONNX Runtime at {}: {reason}", path.display())]
    RuntimeBroken {
        /// The library file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The environment failed earlier in this process (the first error, repeated).
    #[error("{0}")]
    Runtime(String),
    /// A manifest could not be read or parsed.
    #[error("{}: {reason}", path.display())]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong, with the line where known.
        reason: String,
    },
    /// The model file is missing or not a valid ONNX graph.
    #[error("{}: {reason}", path.display())]
    Model {
        /// The `.onnx` file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The manifest and the graph disagree.
    #[error("{}: does not match its graph {}: {reason}; re-export the model or fix the manifest", manifest.display(), model.display())]
    Mismatch {
        /// The manifest file.
        manifest: PathBuf,
        /// The `.onnx` file.
        model: PathBuf,
        /// The first disagreement.
        reason: String,
    },
    /// Inputs handed to a model do not fit its manifest.
    #[error("model {model}: {reason}")]
    BadInput {
        /// The model's name.
        model: String,
        /// What does not fit.
        reason: String,
    },
    /// No model of that name is loaded.
    #[error("no model {name:?} is loaded (loaded: {loaded})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names that are loaded.
        loaded: String,
    },
    /// ONNX Runtime failed while running a model.
    #[error("model {model}: ONNX Runtime failed: {reason}")]
    Run {
        /// The model's name.
        model: String,
        /// ONNX Runtime's message.
        reason: String,
    },
}
