//! One loaded model: an ONNX Runtime session checked against its manifest.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use crate::environment::environment;
use crate::manifest::{Manifest, TensorSpec};
use crate::InferenceError;

/// A named float tensor going into or coming out of a model.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    /// Input or output name.
    pub name: String,
    /// Dimensions.
    pub shape: Vec<i64>,
    /// Row-major values.
    pub data: Vec<f32>,
}

/// A model ready to run.
pub struct Model {
    /// Its manifest.
    pub manifest: Manifest,
    /// Where the manifest was read from.
    pub manifest_path: PathBuf,
    /// Where the graph was read from.
    pub model_path: PathBuf,
    // ort's run needs `&mut Session`; the encoder thread and the scheduler may share a model.
    session: Mutex<Session>,
}

fn dims_match(spec: &[i64], actual: &[i64]) -> bool {
    spec.len() == actual.len()
        && spec
            .iter()
            .zip(actual)
            .all(|(s, a)| *s < 0 || *a < 0 || s == a)
}

fn fmt_shape(s: &[i64]) -> String {
    let parts: Vec<String> = s
        .iter()
        .map(|d| {
            if *d < 0 {
                "N".to_string()
            } else {
                d.to_string()
            }
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl Model {
    /// Loads the model described by the manifest at `manifest_path`, with `threads` intra-op
    /// threads, and checks that graph and manifest agree.
    pub fn load(manifest_path: &Path, threads: usize) -> Result<Self, InferenceError> {
        let manifest = Manifest::load(manifest_path)?;
        let model_path = manifest.model_path(manifest_path);
        let bad_model = |reason: String| InferenceError::Model {
            path: model_path.clone(),
            reason,
        };
        if !model_path.is_file() {
            return Err(bad_model(format!(
                "missing (named by {}); train and export it with `python -m tether_train`",
                manifest_path.display()
            )));
        }
        let env = environment()?;
        let session = Session::builder(env)
            .and_then(|b| b.with_intra_threads(threads.max(1)).map_err(Into::into))
            .and_then(|mut b| b.commit_from_file(&model_path))
            .map_err(|e| bad_model(format!("not a loadable ONNX model: {e}")))?;
        let mismatch = |reason: String| InferenceError::Mismatch {
            manifest: manifest_path.to_path_buf(),
            model: model_path.clone(),
            reason,
        };
        let check = |what: &str, specs: &[TensorSpec], outlets: &[ort::value::Outlet]| {
            let names: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
            if specs.len() != outlets.len() {
                return Err(mismatch(format!(
                    "the manifest lists {} {what}s, the graph has {} ({})",
                    specs.len(),
                    outlets.len(),
                    names.join(", ")
                )));
            }
            for spec in specs {
                let outlet = outlets
                    .iter()
                    .find(|o| o.name() == spec.name)
                    .ok_or_else(|| {
                        mismatch(format!(
                            "{what} {:?} is not in the graph (it has {})",
                            spec.name,
                            names.join(", ")
                        ))
                    })?;
                if let ValueType::Tensor { shape, .. } = outlet.dtype() {
                    let graph: Vec<i64> = shape.iter().copied().collect();
                    if !dims_match(&spec.shape, &graph) {
                        return Err(mismatch(format!(
                            "{what} {:?} is {} in the manifest but {} in the graph",
                            spec.name,
                            fmt_shape(&spec.shape),
                            fmt_shape(&graph)
                        )));
                    }
                }
            }
            Ok(())
        };
        check("input", &manifest.inputs, session.inputs())?;
        check("output", &manifest.outputs, session.outputs())?;
        Ok(Self {
            manifest,
            manifest_path: manifest_path.to_path_buf(),
            model_path,
            session: Mutex::new(session),
        })
    }

    /// The model's name.
    pub fn name(&self) -> &str {
        &self.manifest.model.name
    }

    /// Runs the model on `inputs` (every manifest input, by name) and returns every output.
    pub fn run(&self, inputs: &[NamedTensor]) -> Result<Vec<NamedTensor>, InferenceError> {
        let bad = |reason: String| InferenceError::BadInput {
            model: self.name().to_string(),
            reason,
        };
        let mut values: Vec<(String, ort::session::SessionInputValue<'_>)> = Vec::new();
        for spec in &self.manifest.inputs {
            let t = inputs
                .iter()
                .find(|t| t.name == spec.name)
                .ok_or_else(|| bad(format!("input {:?} missing", spec.name)))?;
            if !dims_match(&spec.shape, &t.shape) || t.shape.iter().any(|d| *d < 0) {
                return Err(bad(format!(
                    "input {:?} has shape {}, expected {}",
                    t.name,
                    fmt_shape(&t.shape),
                    fmt_shape(&spec.shape)
                )));
            }
            let n: i64 = t.shape.iter().product();
            if n as usize != t.data.len() {
                return Err(bad(format!(
                    "input {:?}: shape {} needs {n} values, got {}",
                    t.name,
                    fmt_shape(&t.shape),
                    t.data.len()
                )));
            }
            if t.data.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("input {:?} holds NaN or infinity", t.name)));
            }
            // A view, not a copy: ONNX Runtime reads the caller's buffer in place.
            let v = TensorRef::from_array_view((t.shape.clone(), t.data.as_slice()))
                .map_err(|e| bad(e.to_string()))?;
            values.push((spec.name.clone(), v.into()));
        }
        let run_err = |e: ort::Error| InferenceError::Run {
            model: self.name().to_string(),
            reason: e.to_string(),
        };
        let mut session = self
            .session
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let outputs = session.run(values).map_err(run_err)?;
        let mut result = Vec::with_capacity(self.manifest.outputs.len());
        for spec in &self.manifest.outputs {
            let v = outputs.get(&spec.name).ok_or_else(|| InferenceError::Run {
                model: self.name().to_string(),
                reason: format!("output {:?} missing", spec.name),
            })?;
            let (shape, data) = v.try_extract_tensor::<f32>().map_err(run_err)?;
            result.push(NamedTensor {
                name: spec.name.clone(),
                shape: shape.iter().copied().collect(),
                data: data.to_vec(),
            });
        }
        Ok(result)
    }
}
