//! The backend factory: backends by name (`--backend NAME`, or a task's `[backend]` table).

pub mod null;
pub mod sim;

use crate::backend::Backend;
use crate::context::HostContext;
use crate::task::{Task, TaskError};

pub use null::NullBackend;
pub use sim::SimHardware;

/// The backends this host can open.
pub const NAMES: [&str; 2] = ["sim", "null"];

/// Why a backend could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// No backend of that name.
    #[error("no backend {name:?}; this host has {}", NAMES.join(", "))]
    Unknown {
        /// The name asked for.
        name: String,
    },
    /// The task's scene could not be built.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// The simulator refused the scene.
    #[error(transparent)]
    Sim(#[from] tether_sim::SimError),
}

/// Opens the backend `name` for an episode of `task` from `seed`.
pub fn open(name: &str, task: &Task, seed: u64) -> Result<Box<dyn Backend>, BackendError> {
    match name {
        "sim" => {
            let sim = tether_sim::Sim::new(task.scene(seed)?, seed)?;
            Ok(Box::new(SimHardware::new(sim, task.marker_colours())))
        }
        "null" => Ok(Box::new(NullBackend::default())),
        other => Err(BackendError::Unknown {
            name: other.to_string(),
        }),
    }
}

/// A host context over the backend `name` (the task's `[backend]` when `None`) for one
/// episode of `task`.
pub fn context(task: &Task, seed: u64, name: Option<&str>) -> Result<HostContext, BackendError> {
    let name = name.unwrap_or(&task.file.backend.name);
    Ok(HostContext::new(open(name, task, seed)?, task, seed))
}
