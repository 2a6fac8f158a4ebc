//! Demonstration datasets in the LeRobot v3 layout, readable with plain pyarrow:
//!
//! ```text
//! meta/info.json                               features, fps, shapes, paths, totals
//! meta/stats.json                              mean/std/min/max/count per feature
//! meta/tasks.parquet                           task_index, task
//! meta/episodes/chunk-000/file-000.parquet     one row per complete episode
//! data/chunk-CCC/file-FFF.parquet              one file per episode, one row per step
//! ```
//!
//! Images are LeRobot's `image` dtype: a struct of PNG `bytes` and a `path` inside the
//! Parquet file. Every file is written under a temporary name (`*.partial`) and renamed; the
//! rename of the episodes table commits an episode, so a dataset whose writer is killed holds
//! exactly its complete episodes, no data file that its tables do not list, and nothing that
//! [`DatasetWriter::resume`] cannot complete or roll back.

pub mod feature;
mod resume;
pub mod stats;
pub mod writer;

pub use feature::{Feature, FeatureKind, Value};
pub use writer::{DatasetWriter, EpisodeSummary};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The layout version written (LeRobot's `codebase_version`).
pub const CODEBASE_VERSION: &str = "v3.0";

/// Episodes per chunk directory.
pub const CHUNK_SIZE: usize = 1000;

/// Why a dataset could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be written or renamed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The output directory already holds something.
    #[error("{}: {}", path.display(), if *resumable {
        "already holds a dataset; continue it with --resume or choose a new output directory"
    } else {
        "already holds other files; choose a new output directory"
    })]
    NotEmpty {
        /// The directory.
        path: PathBuf,
        /// Whether it holds a dataset that could be resumed.
        resumable: bool,
    },
    /// An existing dataset cannot be continued.
    #[error("{}: cannot resume: {reason}", path.display())]
    Resume {
        /// The file or directory at fault.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },
    /// A step does not fit the dataset's features.
    #[error("episode {episode}, step {step}: {reason}")]
    BadStep {
        /// Episode index.
        episode: usize,
        /// Step within it.
        step: usize,
        /// What is wrong.
        reason: String,
    },
    /// Parquet or Arrow refused the data.
    #[error("{}: {reason}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The library's message.
        reason: String,
    },
}

/// Every file under `root` by its path relative to it, with its bytes: two datasets are the
/// same dataset when these are equal.
pub fn contents(root: &Path) -> Result<BTreeMap<PathBuf, Vec<u8>>, DatasetError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DatasetError::Io { path, source }
    };
    let mut out = BTreeMap::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).map_err(io(&d))? {
            let p = e.map_err(io(&d))?.path();
            if p.is_dir() {
                dirs.push(p);
            } else if let Ok(rel) = p.strip_prefix(root) {
                out.insert(rel.to_path_buf(), std::fs::read(&p).map_err(io(&p))?);
            }
        }
    }
    Ok(out)
}
