//! Errors of the simulator.

use std::path::PathBuf;

/// What can go wrong when building or using a simulation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scene asks for something the simulator cannot represent.
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// A PNG could not be encoded.
    #[error("PNG encoding failed: {0}")]
    Png(String),
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}
