//! Plugin discovery and the errors for libraries that must not load.

use std::path::Path;

use crate::common::{future_abi_plugin, old_abi_plugin, plugin_dir, test_plugins, tether, text};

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
        ("libold_abi.so", old_abi_plugin()),
        ("libnot_a_plugin.so", system_lib),
        ("libtruncated.so", truncated.path()),
        (
            "libzz_duplicate.so",
            &test_plugins().join("libdup_skill.so"),
        ),
        ("wiggle.so", &test_plugins().join("libwiggle_skill.so")),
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
    for (file, theirs) in [("libfuture_abi.so", "0.4.0"), ("libold_abi.so", "0.2.1")] {
        let abi = line(file);
        assert!(
            abi.contains(&format!("ABI {theirs}"))
                && abi.contains(&format!("ABI {}", tether_skill_api::ABI_VERSION)),
            "must name both versions: {abi}"
        );
    }
    assert!(line("libnot_a_plugin.so").contains("not a tether plugin"));
    assert!(line("libtruncated.so").contains("truncated or corrupt"));
    assert!(line("wiggle.so").contains("not named libNAME.so"));
    assert_eq!(
        stderr.matches("libzz_duplicate.so").count(),
        1,
        "a duplicate is reported once: {stderr}"
    );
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

/// The committed schema is what the binary prints with the shipped plugins next to it
/// (regenerate with `cargo build --workspace && target/debug/tether schema > configs/task.schema.json`).
#[test]
fn the_committed_task_schema_is_current_and_has_every_plugins_table() {
    let out = tether(&["schema"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let committed = std::fs::read_to_string(crate::common::root().join("configs/task.schema.json"))
        .expect("configs/task.schema.json");
    assert!(
        stdout == committed,
        "configs/task.schema.json is stale: run `target/debug/tether schema > configs/task.schema.json`"
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    for p in ["pickup", "perturb", "go_next", "route", "route_scripted"] {
        assert!(
            v["properties"]["primitives"]["properties"][p].is_object(),
            "no schema for [primitives.{p}]"
        );
    }
    assert!(
        v["properties"]["primitives"]["properties"]["pickup"]["properties"]["lift"].is_object(),
        "the pickup table's keys are described"
    );
    assert!(
        v["properties"]["selectors"]["properties"]["learned"]["properties"]["advance_confidence"]
            .is_object(),
        "each selector's table is described under [selectors.NAME]"
    );
    let backend = &v["definitions"]["BackendEntry"];
    assert!(
        backend["properties"]["franka"]["properties"]["url"].is_object()
            && backend["additionalProperties"] == false,
        "[backend.franka] is described and no other backend table is allowed: {backend}"
    );
}

#[test]
fn check_builds_every_configured_plugin_and_points_at_a_bad_key() {
    let dir = tempfile::tempdir().expect("temp");
    let base = std::fs::read_to_string(crate::common::root().join("configs/tasks/one_clip_a.toml"))
        .expect("task");
    let cases = [
        ("[primitives.pickup]\nlift = 1.5\n", "pickup", "lift 1.5"),
        (
            "[primitives.pickup]\nlfit = 0.1\n",
            "pickup",
            "unknown field `lfit`",
        ),
        (
            "[primitives.go_next]\ntravel_height = \"high\"\n",
            "go_next",
            "travel_height",
        ),
        (
            "[primitives.sweep]\nwidth = 1\n",
            "sweep",
            "no loaded plugin provides",
        ),
        // The tables of selectors other than the task's own are built too.
        (
            "[selectors.learned]\nadvance_confidence = 1.5\n",
            "learned",
            "advance_confidence must be",
        ),
        ("[selectors.flat_bc]\nx = 1\n", "flat_bc", "no selector"),
    ];
    for (i, (table, name, needle)) in cases.into_iter().enumerate() {
        let body = base.replace("[primitives]\n", &format!("[primitives]\n{table}"));
        assert_ne!(body, base, "the task has a [primitives] table to extend");
        let path = dir.path().join(format!("t{i}.toml"));
        std::fs::write(&path, &body).expect("write");
        let key = table.lines().nth(1).expect("a key line");
        let line = body.lines().position(|l| l == key).map(|n| n + 1);
        let out = tether(&["check", path.to_str().expect("utf8")]);
        let (_, stderr) = text(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(name) && stderr.contains(needle),
            "{name}: {stderr}"
        );
        let at = format!("{}:", path.display());
        assert!(stderr.contains(&at), "names the file: {stderr}");
        // A missing plugin is pointed at by its table's header.
        if let (Some(l), false) = (line, ["sweep", "flat_bc"].contains(&name)) {
            assert!(
                stderr.contains(&format!("{}:{l}:", path.display())),
                "{name}: wanted line {l} in {stderr}"
            );
        }
    }
    let out = tether(&[
        "check",
        crate::common::root()
            .join("configs/tasks/three_clips_a.toml")
            .to_str()
            .expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(
        out.status.success(),
        "the shipped default task checks: {stderr}"
    );
    assert!(
        stdout.contains("plugins: selector state_machine"),
        "{stdout}"
    );
}

/// A primitive written against the skill ABI in 25 lines (tests/plugins/wiggle_skill) loads
/// and its configuration is checked with the key's line.
#[test]
fn a_25_line_primitive_loads_and_has_its_config_checked() {
    let src = std::fs::read_to_string(
        crate::common::root().join("tests/plugins/wiggle_skill/src/lib.rs"),
    )
    .expect("source");
    assert!(src.lines().count() <= 25, "the example grew past 25 lines");
    let dir = plugin_dir(&[
        (
            "libwiggle_skill.so",
            &test_plugins().join("libwiggle_skill.so"),
        ),
        (
            "libhello_skill.so",
            &test_plugins().join("libhello_skill.so"),
        ),
    ]);
    let base = std::fs::read_to_string(crate::common::root().join("configs/tasks/one_clip_a.toml"))
        .expect("task");
    let tmp = tempfile::tempdir().expect("temp");
    for (amplitude, ok) in [("0.02", true), ("0.5", false)] {
        let body = base.replace(
            "[primitives]\n",
            &format!("[primitives]\n[primitives.wiggle]\namplitude = {amplitude}\nticks = 4\n"),
        );
        let path = tmp.path().join(format!("w{ok}.toml"));
        std::fs::write(&path, &body).expect("write");
        let out = tether(&[
            "check",
            path.to_str().expect("utf8"),
            "--plugin-dir",
            dir.path().to_str().expect("utf8"),
        ]);
        let (_, stderr) = text(&out);
        assert_eq!(out.status.success(), ok, "{amplitude}: {stderr}");
        if !ok {
            let line = body
                .lines()
                .position(|l| l.starts_with("amplitude"))
                .expect("line")
                + 1;
            assert!(
                stderr.contains(&format!("{}:{line}:", path.display()))
                    && stderr.contains("wiggle: amplitude"),
                "{stderr}"
            );
        }
    }
}
