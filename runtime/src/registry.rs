//! Finds plugin libraries, loads them, and indexes their skills by name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tether_skill_api::host::{load_library, LoadError, PrimitiveEntry, SelectorEntry};

/// The environment variable with extra plugin directories (`:`-separated).
pub const PLUGIN_PATH_VAR: &str = "TETHER_PLUGIN_PATH";

/// A skill a library offers, with where it came from.
#[derive(Clone)]
pub struct Registered<E> {
    /// The factory.
    pub entry: E,
    /// The library file.
    pub library: PathBuf,
}

/// Something wrong with a plugin library; the library (or the skill) was skipped.
#[derive(Debug, thiserror::Error)]
pub enum Problem {
    /// The library could not be loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// Two libraries offer a skill of the same name; the first one found is kept.
    #[error("{kind} {name:?} from {} is already provided by {}; skipped (rename one of them)", second.display(), first.display())]
    Duplicate {
        /// `primitive` or `selector`.
        kind: &'static str,
        /// The skill's name.
        name: String,
        /// The library that provides it.
        first: PathBuf,
        /// The library skipped.
        second: PathBuf,
    },
    /// A shared library in a plugin directory whose name plugins do not have.
    #[error("{}: a shared library not named {}NAME{}; skipped (rename it to load it as a plugin)", path.display(), std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX)]
    Misnamed {
        /// The file.
        path: PathBuf,
    },
    /// A plugin directory could not be read.
    #[error("cannot read plugin directory {}: {reason}", dir.display())]
    Directory {
        /// The directory.
        dir: PathBuf,
        /// Why.
        reason: String,
    },
}

/// A library that loaded.
#[derive(Clone, Debug)]
pub struct LibraryInfo {
    /// Its file.
    pub path: PathBuf,
    /// The ABI version it was built against.
    pub abi_version: String,
}

/// All loaded skills, and what went wrong on the way.
#[derive(Default)]
pub struct Registry {
    /// Primitives by name.
    pub primitives: BTreeMap<String, Registered<PrimitiveEntry>>,
    /// Selectors by name.
    pub selectors: BTreeMap<String, Registered<SelectorEntry>>,
    /// Libraries loaded.
    pub libraries: Vec<LibraryInfo>,
    /// Problems met, in the order found.
    pub problems: Vec<Problem>,
}

impl Registry {
    /// Loads every plugin from, in order: the directory of the running binary, each directory
    /// in `TETHER_PLUGIN_PATH`, then `extra_dirs`.
    pub fn discover(extra_dirs: &[PathBuf]) -> Self {
        let mut dirs = Vec::new();
        if let Some(dir) = std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
        {
            dirs.push(dir);
        }
        if let Some(paths) = std::env::var_os(PLUGIN_PATH_VAR) {
            dirs.extend(std::env::split_paths(&paths).filter(|p| !p.as_os_str().is_empty()));
        }
        dirs.extend(extra_dirs.iter().cloned());
        let mut reg = Self::default();
        let mut seen = Vec::new();
        for dir in dirs {
            let canon = dir.canonicalize().unwrap_or_else(|_| dir.clone());
            if !seen.contains(&canon) {
                seen.push(canon);
                reg.load_dir(&dir);
            }
        }
        reg
    }

    /// Loads every `lib*.so` (the platform's library naming) in `dir`, sorted by file name so
    /// that the first-found rule is deterministic.
    pub fn load_dir(&mut self, dir: &Path) {
        let entries = match std::fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) => {
                self.problems.push(Problem::Directory {
                    dir: dir.to_path_buf(),
                    reason: e.to_string(),
                });
                return;
            }
        };
        let all: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        for p in all.iter().filter(|p| misnamed_library(p)) {
            self.problems.push(Problem::Misnamed { path: p.clone() });
        }
        let mut files: Vec<PathBuf> = all.into_iter().filter(|p| is_library_file(p)).collect();
        files.sort();
        for f in files {
            self.load_file(&f);
        }
    }

    /// Loads one library file.
    pub fn load_file(&mut self, path: &Path) {
        let lib = match load_library(path) {
            Ok(lib) => lib,
            Err(e) => {
                self.problems.push(e.into());
                return;
            }
        };
        for p in &lib.primitives {
            insert(
                &mut self.primitives,
                &mut self.problems,
                "primitive",
                p.name(),
                *p,
                &lib.path,
            );
        }
        for s in &lib.selectors {
            insert(
                &mut self.selectors,
                &mut self.problems,
                "selector",
                s.name(),
                *s,
                &lib.path,
            );
        }
        self.libraries.push(LibraryInfo {
            path: lib.path,
            abi_version: lib.abi_version,
        });
    }
}

fn insert<E>(
    map: &mut BTreeMap<String, Registered<E>>,
    problems: &mut Vec<Problem>,
    kind: &'static str,
    name: &str,
    entry: E,
    library: &Path,
) {
    if let Some(existing) = map.get(name) {
        let p = Problem::Duplicate {
            kind,
            name: name.to_string(),
            first: existing.library.clone(),
            second: library.to_path_buf(),
        };
        // Reported once, by whoever lists the problems.
        problems.push(p);
    } else {
        map.insert(
            name.to_string(),
            Registered {
                entry,
                library: library.to_path_buf(),
            },
        );
    }
}

/// Whether `path` looks like a shared library but is not named as plugins are (`x.so`,
/// `libx.so.1`), so that it is reported instead of skipped in silence.
pub fn misnamed_library(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    let suffix = std::env::consts::DLL_SUFFIX;
    let shared = name.ends_with(suffix) || name.contains(&format!("{suffix}."));
    shared && !is_library_file(path) && path.is_file()
}

/// Whether `path` is named like a shared library of this platform (`lib*.so` on Linux).
pub fn is_library_file(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    name.starts_with(std::env::consts::DLL_PREFIX)
        && name.ends_with(std::env::consts::DLL_SUFFIX)
        && path.is_file()
}
