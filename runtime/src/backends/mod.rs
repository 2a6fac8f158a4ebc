//! The backend factory: backends by name (`--backend NAME`, or a task's `[backend]` table):
//! the host's own `null`, and the work cell's (the simulator of `tether-cable` is `sim`).

pub mod null;

use crate::backend::Backend;
use crate::context::HostContext;
use crate::task::{Task, WorkCell};

pub use null::NullBackend;

/// The host's own backend: a kinematic arm on a virtual clock.
pub const NULL: &str = "null";

/// The backends a task of `cell` may name: the cell's, then the host's.
pub fn names(cell: &dyn WorkCell) -> Vec<&'static str> {
    let mut v = cell.backends().to_vec();
    v.push(NULL);
    v
}

/// Why a backend could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// No backend of that name.
    #[error("no backend {name:?}; this host has {}", known.join(", "))]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names it has.
        known: Vec<&'static str>,
    },
    /// The backend refused the task (its scene, its devices).
    #[error("{task}: the {name} backend could not start: {message}")]
    Open {
        /// The backend.
        name: String,
        /// The task file.
        task: String,
        /// Why.
        message: String,
    },
}

/// Opens the backend `name` for an episode of `task` from `seed`.
pub fn open(name: &str, task: &Task, seed: u64) -> Result<Box<dyn Backend>, BackendError> {
    if name == NULL {
        return Ok(Box::new(NullBackend::default()));
    }
    match task.cell.open_backend(name, task, seed) {
        Some(Ok(b)) => Ok(b),
        Some(Err(message)) => Err(BackendError::Open {
            name: name.to_string(),
            task: task.path.display().to_string(),
            message,
        }),
        None => Err(BackendError::Unknown {
            name: name.to_string(),
            known: names(task.cell),
        }),
    }
}

/// A host context over the backend `name` (the task's when `None`) for one episode of `task`.
pub fn context(task: &Task, seed: u64, name: Option<&str>) -> Result<HostContext, BackendError> {
    let name = name.unwrap_or(task.backend_name());
    Ok(HostContext::new(open(name, task, seed)?, task, seed))
}
