//! The models a host has loaded, by name.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use crate::manifest::ModelKind;
use crate::model::Model;
use crate::InferenceError;

/// Every model of a models directory, by name.
#[derive(Default, Clone)]
pub struct ModelStore {
    models: BTreeMap<String, Arc<Model>>,
}

impl ModelStore {
    /// Loads every manifest (`*.toml`) in `dir`, each model with `threads` intra-op threads.
    pub fn load_dir(dir: &Path, threads: usize) -> Result<Self, InferenceError> {
        let entries = std::fs::read_dir(dir).map_err(|e| InferenceError::Manifest {
            path: dir.to_path_buf(),
            reason: format!("cannot read the models directory: {e}"),
        })?;
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        paths.sort();
        if paths.is_empty() {
            return Err(InferenceError::Manifest {
                path: dir.to_path_buf(),
                reason: "no model manifests (*.toml) in this directory".into(),
            });
        }
        let mut store = Self::default();
        for p in paths {
            let m = Model::load(&p, threads)?;
            store.insert(m);
        }
        Ok(store)
    }

    /// Adds a loaded model (replacing one of the same name).
    pub fn insert(&mut self, model: Model) {
        self.models
            .insert(model.name().to_string(), Arc::new(model));
    }

    /// The model called `name`.
    pub fn get(&self, name: &str) -> Result<&Arc<Model>, InferenceError> {
        self.models
            .get(name)
            .ok_or_else(|| InferenceError::Unknown {
                name: name.to_string(),
                loaded: self.names().join(", "),
            })
    }

    /// Names of the loaded models.
    pub fn names(&self) -> Vec<String> {
        self.models.keys().cloned().collect()
    }

    /// The first encoder by name, if one is loaded.
    pub fn encoder(&self) -> Option<&Arc<Model>> {
        self.encoders().next()
    }

    /// Every loaded encoder, by name.
    pub fn encoders(&self) -> impl Iterator<Item = &Arc<Model>> {
        self.models
            .values()
            .filter(|m| m.manifest.model.kind == ModelKind::Encoder)
    }

    /// Every loaded model with a `[head]` (the readers of encoder features), by name.
    pub fn heads(&self) -> impl Iterator<Item = &Arc<Model>> {
        self.models.values().filter(|m| m.manifest.head.is_some())
    }

    /// Whether no model is loaded.
    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }
}
