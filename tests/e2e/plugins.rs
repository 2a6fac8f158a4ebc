//! Plugin discovery and the errors for libraries that must not load.

use std::path::Path;

use crate::common::{future_abi_plugin, plugin_dir, test_plugins, tether, text};

#[test]
fn a_new_plugin_loads_from_plugin_dir_without_touching_the_runtime() {
    let dir = plugin_dir(&[(
        "libhello_skill.so",
        &test_plugins().join("libhello_skill.so"),
    )]);
    let out = tether(&[
        "plugins",
        "--plugin-dir",
        dir.path().to_str().expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("primitive wave"), "{stdout}");
    assert!(stdout.contains("selector  wave_twice"), "{stdout}");
    assert!(!stderr.contains("skipped"), "{stderr}");
}

#[test]
fn broken_libraries_are_reported_by_path_and_the_rest_still_load() {
    let hello = test_plugins().join("libhello_skill.so");
    let truncated = tempfile::NamedTempFile::new().expect("temp");
    let bytes = std::fs::read(&hello).expect("read plugin");
    std::fs::write(truncated.path(), &bytes[..5000]).expect("write truncated");
    let system_lib = [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
        "/lib64/libm.so.6",
        "/usr/lib/libm.so.6",
    ]
    .into_iter()
    .map(Path::new)
    .find(|p| p.exists())
    .expect("a system shared library to stand in for a non-plugin .so");
    let dir = plugin_dir(&[
        ("libhello_skill.so", &hello),
        ("libfuture_abi.so", future_abi_plugin()),
        ("libnot_a_plugin.so", system_lib),
        ("libtruncated.so", truncated.path()),
        (
            "libzz_duplicate.so",
            &test_plugins().join("libdup_skill.so"),
        ),
    ]);
    let out = tether(&[
        "plugins",
        "--plugin-dir",
        dir.path().to_str().expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(
        out.status.success(),
        "the host must survive bad plugins: {stderr}"
    );
    let line = |name: &str| {
        stderr
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("no report for {name}:\n{stderr}"))
            .to_string()
    };
    let abi = line("libfuture_abi.so");
    assert!(
        abi.contains("ABI 0.2.0")
            && abi.contains(&format!("ABI {}", tether_skill_api::ABI_VERSION)),
        "must name both versions: {abi}"
    );
    assert!(line("libnot_a_plugin.so").contains("not a tether plugin"));
    assert!(line("libtruncated.so").contains("truncated or corrupt"));
    let dup = line("libzz_duplicate.so");
    assert!(
        dup.contains("\"wave\"") && dup.contains("libhello_skill.so"),
        "must name the skill and both files: {dup}"
    );
    // The good library still provides its skills, once.
    assert_eq!(stdout.matches("primitive wave").count(), 1, "{stdout}");
    assert!(
        stdout.contains("libhello_skill.so") && stdout.contains("selector  wave_twice"),
        "{stdout}"
    );
}

#[test]
fn version_names_the_skill_abi() {
    let (stdout, _) = text(&tether(&["--version"]));
    assert!(
        stdout.contains(&format!("skill ABI {}", tether_skill_api::ABI_VERSION)),
        "{stdout}"
    );
}
