//! Episodes in the simulator with real plugins.

use crate::common::{plugin_dir, root, test_plugins, tether, tether_env, text};

fn run_json(
    selector: &str,
    seed: u64,
    dir: &std::path::Path,
) -> (std::process::Output, serde_json::Value) {
    run_json_env(selector, seed, dir, &[])
}

fn run_json_env(
    selector: &str,
    seed: u64,
    dir: &std::path::Path,
    env: &[(&str, &str)],
) -> (std::process::Output, serde_json::Value) {
    let task = root().join("configs/tasks/one_clip_a.toml");
    let out = tether_env(
        &[
            "run",
            task.to_str().expect("utf8"),
            "--selector",
            selector,
            "--seed",
            &seed.to_string(),
            "--json",
            "--plugin-dir",
            dir.to_str().expect("utf8"),
        ],
        env,
    );
    let (stdout, stderr) = text(&out);
    assert!(
        matches!(out.status.code(), Some(0 | 1 | 3)),
        "tether run could not run the episode: {stderr}"
    );
    let line = stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no output; stderr: {stderr}"));
    (
        out.clone(),
        serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}")),
    )
}

fn hello_and_panicky() -> tempfile::TempDir {
    plugin_dir(&[
        (
            "libhello_skill.so",
            &test_plugins().join("libhello_skill.so"),
        ),
        (
            "libpanicky_skill.so",
            &test_plugins().join("libpanicky_skill.so"),
        ),
    ])
}

#[test]
fn an_episode_completes_with_the_simulators_verdict() {
    let dir = hello_and_panicky();
    let (out, r) = run_json("wave_twice", 3, dir.path());
    assert_eq!(r["success"], false, "nothing routes a cable by waving: {r}");
    assert_eq!(out.status.code(), Some(1), "a failed episode exits 1");
    assert_eq!(r["failed_clip"], 0);
    assert_eq!(r["routed"], serde_json::json!([false]));
    assert_eq!(r["failure_class"], "not_routed");
    let names: Vec<&str> = r["primitives"]
        .as_array()
        .expect("list")
        .iter()
        .map(|p| p["name"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["wave", "wave"], "the selector saw its history: {r}");
    assert!(r["primitives"][0]["ticks"].as_u64().expect("ticks") > 1);
    assert!(
        r["duration"].as_f64().expect("duration") > 0.5,
        "simulated time passed: {r}"
    );
}

#[test]
fn the_same_seed_replays_the_same_episode() {
    let dir = hello_and_panicky();
    let (_, a) = run_json("wave_twice", 11, dir.path());
    let (_, b) = run_json("wave_twice", 11, dir.path());
    let (_, c) = run_json("wave_twice", 12, dir.path());
    assert_eq!(a, b, "same seed, same record");
    assert!(a["state_digest"].is_string());
    assert_ne!(
        a["state_digest"], c["state_digest"],
        "another seed lays the cord differently"
    );
}

#[test]
fn a_panicking_plugin_leaves_the_host_alive_the_arm_stopped_and_the_episode_failed() {
    let dir = hello_and_panicky();
    // With backtraces asked for, as a developer's shell often has them: the plugin's panic is
    // reported by the host, not printed and resolved inside the call, whose time the watchdog
    // counts (session 27: judged a timeout on a loaded machine).
    let (out, r) = run_json_env("run_panicky", 1, dir.path(), &[("RUST_BACKTRACE", "full")]);
    assert_eq!(r["success"], false);
    assert_eq!(r["failure_class"], "plugin_error");
    assert_eq!(r["failed_plugin"], "panicky");
    assert_eq!(out.status.code(), Some(3), "a plugin fault exits 3");
    assert!(
        r["failure_detail"]
            .as_str()
            .expect("detail")
            .contains("deliberate panic in tick"),
        "{r}"
    );
    assert!(
        r["failure_detail"]
            .as_str()
            .expect("detail")
            .contains("panicky_skill/src/lib.rs:"),
        "the detail says where the plugin panicked: {r}"
    );
    let (_, stderr) = text(&out);
    assert!(
        !stderr.contains("stack backtrace"),
        "no backtrace printed unless TETHER_PLUGIN_BACKTRACE is set: {stderr}"
    );
    assert_eq!(r["primitives"][0]["name"], "panicky");
    assert_eq!(
        r["final_tcp_speed"].as_f64().expect("speed"),
        0.0,
        "the arm was moving when it panicked and must be stopped: {r}"
    );
}

#[test]
fn direct_actions_run_at_the_control_rate() {
    let dir = hello_and_panicky();
    let (_, r) = run_json("act_twenty", 2, dir.path());
    let acts = r["primitives"].as_array().expect("list");
    assert_eq!(acts.len(), 20, "{r}");
    assert!(
        acts.iter()
            .all(|a| a["name"] == "act" && a["outcome"]["status"] == "succeeded"),
        "{r}"
    );
    let d = r["duration"].as_f64().expect("duration");
    assert!(
        (d - 4.0).abs() < 0.01,
        "20 direct actions at 5 Hz take 4 s, took {d} s"
    );
}

#[test]
fn a_plugin_stuck_in_tick_is_timed_out_with_the_arm_stopped_and_the_run_ends() {
    let dir = hello_and_panicky();
    let started = std::time::Instant::now();
    let (out, r) = run_json("run_stuck", 1, dir.path());
    let took = started.elapsed();
    assert_eq!(out.status.code(), Some(3), "{r}");
    assert_eq!(r["failure_class"], "plugin_timeout", "{r}");
    assert_eq!(r["failed_plugin"], "stuck", "{r}");
    assert_eq!(r["primitives"][0]["outcome"]["status"], "timeout", "{r}");
    assert_eq!(
        r["final_tcp_speed"].as_f64().expect("speed"),
        0.0,
        "the arm was moving when the plugin hung and must be stopped: {r}"
    );
    // The default deadline is 1 s of the plugin's own time; the rest is start-up and the
    // simulator's settling.
    assert!(took.as_secs() < 60, "the run ended cleanly, in {took:?}");
}

#[test]
fn malformed_task_files_are_reported_with_file_line_and_column() {
    let dir = tempfile::tempdir().expect("temp");
    let cases = [
        ("unknown_key.toml", "[[clips]]\nx = 0.0\ny = 0.0\nyaw_deg = 0.0\nmarker = \"red\"\nspeed = 3\n[selector]\nname = \"s\"\n", ":6:9:", "clips[0].speed: unknown field `speed`"),
        ("bad_syntax.toml", "[[clips]\nx = 0.0\n", ":1:", "invalid table header"),
        ("wrong_type.toml", "[[clips]]\nx = \"far\"\ny = 0.0\nyaw_deg = 0.0\nmarker = \"red\"\n[selector]\nname = \"s\"\n", ":2:5:", "invalid type"),
    ];
    for (name, body, position, message) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, body).expect("write");
        let out = tether(&["check", path.to_str().expect("utf8")]);
        let (_, stderr) = text(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        let expected = format!("{}{position}", path.display());
        assert!(
            stderr.contains(&expected) && stderr.contains(message),
            "{name}: wanted {expected} and {message:?} in {stderr}"
        );
    }
}
