//! Builds the test plugins (once per test run) and runs the `tether` binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("runtime/ has a parent")
        .to_path_buf()
}

fn cargo_build(target_dir: &Path, abi_override: Option<&str>, package: Option<&str>) -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.arg("build")
        .arg("--manifest-path")
        .arg(root().join("tests/plugins/Cargo.toml"))
        .arg("--target-dir")
        .arg(target_dir);
    if let Some(p) = package {
        cmd.args(["-p", p]);
    }
    match abi_override {
        Some(v) => cmd.env("TETHER_SKILL_API_TEST_ABI_VERSION", v),
        None => cmd.env_remove("TETHER_SKILL_API_TEST_ABI_VERSION"),
    };
    let out = cmd.output().expect("cargo runs");
    assert!(
        out.status.success(),
        "building test plugins failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    target_dir.join("debug")
}

/// Directory holding libhello_skill.so, libpanicky_skill.so, libdup_skill.so.
pub fn test_plugins() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| cargo_build(&root().join("target/test-plugins"), None, None))
}

/// libhello_skill.so stamped with skill ABI 0.4.0 (a plugin from the future).
pub fn future_abi_plugin() -> &'static Path {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        cargo_build(
            &root().join("target/test-plugins-abi"),
            Some("0.4.0"),
            Some("hello_skill"),
        )
        .join("libhello_skill.so")
    })
}

/// libhello_skill.so stamped with skill ABI 0.2.1, the version before this one. The version
/// is checked before abi_stable's layout check, so this is what a plugin built against the
/// 0.2 skill_api meets.
pub fn old_abi_plugin() -> &'static Path {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        cargo_build(
            &root().join("target/test-plugins-abi-old"),
            Some("0.2.1"),
            Some("hello_skill"),
        )
        .join("libhello_skill.so")
    })
}

/// A directory with only the given files copied in, under the names given.
pub fn plugin_dir(files: &[(&str, &Path)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for (name, src) in files {
        std::fs::copy(src, dir.path().join(name)).expect("copy plugin");
    }
    dir
}

/// Runs `tether` with `args`, with no plugin path from the environment.
pub fn tether(args: &[&str]) -> Output {
    tether_env(args, &[])
}

/// Runs `tether` with `args` and the extra environment `env`, with no plugin path from the
/// environment.
pub fn tether_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(args)
        .env_remove("TETHER_PLUGIN_PATH")
        .envs(env.iter().copied())
        .output()
        .expect("tether runs")
}

/// Runs `tether` with `args` and `input` on its stdin (an operator's answers), with no plugin
/// path from the environment.
pub fn tether_with_input(args: &[&str], input: &str) -> Output {
    use std::io::Write;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(args)
        .env_remove("TETHER_PLUGIN_PATH")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("tether runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("operator input");
    child.wait_with_output().expect("tether ends")
}

/// Stdout and stderr as text.
pub fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
