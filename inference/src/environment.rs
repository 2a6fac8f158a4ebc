//! The process-wide ONNX Runtime environment and the search for its shared library.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::InferenceError;

/// The oldest ONNX Runtime the pinned `ort` (2.0.0-rc.15) works with: its default C API level.
pub const MIN_VERSION: (u32, u32) = (1, 31);

static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The ONNX Runtime library to load: `ORT_DYLIB_PATH` if set, otherwise the one shipped in the
/// `onnxruntime` Python wheel (found by asking `python3` once).
pub fn find_library() -> Result<PathBuf, InferenceError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        return Err(InferenceError::RuntimeMissing(format!(
            "ORT_DYLIB_PATH is {} but no such file exists",
            p.display()
        )));
    }
    let python = crate::python::interpreter();
    let out = Command::new(&python)
        .args([
            "-c",
            "import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))",
        ])
        .output()
        .map_err(|e| InferenceError::RuntimeMissing(format!("could not run {python}: {e}")))?;
    if !out.status.success() {
        return Err(InferenceError::RuntimeMissing(format!(
            "{python} cannot import onnxruntime"
        )));
    }
    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    library_in(&dir).ok_or_else(|| {
        InferenceError::RuntimeMissing(format!("no libonnxruntime.so.1.* in {}", dir.display()))
    })
}

/// The newest `libonnxruntime.so.1.*` in `dir`.
fn library_in(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<(Option<(u32, u32)>, PathBuf)> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so") || n == "libonnxruntime.dylib")
        })
        .map(|p| (version_of(&p), p))
        .collect();
    found.sort();
    found.pop().map(|(_, p)| p)
}

/// The (major, minor) version in a file name like `libonnxruntime.so.1.32.0`.
fn version_of(path: &Path) -> Option<(u32, u32)> {
    let name = path.file_name()?.to_str()?;
    let rest = name.strip_prefix("libonnxruntime.so.")?;
    let mut it = rest.split('.');
    Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
}

/// The process's ONNX Runtime environment, created on first use.
pub fn environment() -> Result<&'static ort::environment::Environment, InferenceError> {
    let env = ENV.get_or_init(|| {
        let path = find_library().map_err(|e| e.to_string())?;
        if let Some(v) = version_of(&path) {
            if v < MIN_VERSION {
                return Err(InferenceError::RuntimeBroken {
                    path,
                    reason: format!(
                        "version {}.{} is older than {}.{}; pip install -r training/requirements.txt",
                        v.0, v.1, MIN_VERSION.0, MIN_VERSION.1
                    ),
                }
                .to_string());
            }
        }
        tracing::debug!(library = %path.display(), "loading ONNX Runtime");
        let builder = ort::init_from(&path).map_err(|e| {
            InferenceError::RuntimeBroken {
                path: path.clone(),
                reason: e.to_string(),
            }
            .to_string()
        })?;
        builder.with_name("tether").build().map_err(|e| {
            InferenceError::RuntimeBroken {
                path,
                reason: e.to_string(),
            }
            .to_string()
        })
    });
    env.as_ref().map_err(|e| InferenceError::Runtime(e.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_newest_versioned_library() {
        let dir = tempfile::tempdir().expect("tempdir");
        for n in [
            "libonnxruntime.so.1.9.0",
            "libonnxruntime.so.1.32.0",
            "libonnxruntime_providers_shared.so",
            "other.so",
        ] {
            std::fs::write(dir.path().join(n), b"").expect("write");
        }
        let p = library_in(dir.path()).expect("found");
        assert_eq!(
            p.file_name().and_then(|n| n.to_str()),
            Some("libonnxruntime.so.1.32.0")
        );
        assert_eq!(version_of(&p), Some((1, 32)));
        assert!(library_in(&dir.path().join("missing")).is_none());
    }
}
