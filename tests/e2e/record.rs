//! Recording episodes and the operator channel.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{root, tether, text};

fn task(name: &str) -> String {
    root()
        .join("configs/tasks")
        .join(name)
        .to_str()
        .expect("utf8")
        .to_string()
}

fn lines(path: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

#[test]
fn a_recorded_episode_is_written_whole() {
    let dir = tempfile::tempdir().expect("temp");
    let out = tether(&[
        "run",
        &task("one_clip_a.toml"),
        "--seed",
        "2",
        "--record",
        dir.path().to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    let file = dir.path().join("one_clip_a__state_machine__seed2.jsonl");
    let ev = lines(&file);
    assert_eq!(ev.first().map(|e| e["event"].clone()), Some("start".into()));
    assert_eq!(ev.last().map(|e| e["event"].clone()), Some("end".into()));
    let count = |kind: &str| ev.iter().filter(|e| e["event"] == kind).count();
    assert_eq!(count("decision"), 4, "pickup, route x2, go_next");
    assert!(count("tick") >= 4 && count("primitive") == 4);
    assert!(!dir
        .path()
        .join("one_clip_a__state_machine__seed2.partial.jsonl")
        .exists());
}

#[test]
fn a_killed_recording_keeps_the_episode_in_flight_as_partial() {
    let dir = tempfile::tempdir().expect("temp");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args([
            "run",
            &task("three_clips_b.toml"),
            "--seed",
            "1",
            "--record",
            dir.path().to_str().expect("utf8"),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let partial = dir
        .path()
        .join("three_clips_b__state_machine__seed1.partial.jsonl");
    let start = Instant::now();
    // Wait until a few ticks are on disk, then kill without warning.
    while std::fs::read_to_string(&partial)
        .map(|t| t.lines().count())
        .unwrap_or(0)
        < 6
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "recording never started"
        );
        assert!(
            child.try_wait().expect("poll").is_none(),
            "the episode ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("kill");
    child.wait().expect("reap");
    let ev = lines(&partial);
    assert_eq!(
        ev[0]["event"], "start",
        "what was sent before the kill is on disk"
    );
    assert!(
        ev.iter().all(|e| e["event"] != "end"),
        "and it is not passed off as complete"
    );
    assert!(!dir
        .path()
        .join("three_clips_b__state_machine__seed1.jsonl")
        .exists());
}

#[test]
fn the_operator_overrides_a_decision_through_the_channel() {
    let dir = tempfile::tempdir().expect("temp");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tether"))
        .args([
            "run",
            &task("one_clip_a.toml"),
            "--seed",
            "1",
            "--json",
            "--operator",
            "--record",
            dir.path().to_str().expect("utf8"),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // Override the first decision (pickup) with go_next, which ends a one-clip episode.
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(b"o go_next\n")
        .expect("write");
    let out = child.wait_with_output().expect("run");
    let (stdout, stderr) = text(&out);
    assert_eq!(
        out.status.code(),
        Some(1),
        "moving on at once fails the episode, which exits 1: {stderr}"
    );
    assert!(
        stderr.contains("selector proposes \"pickup\""),
        "the proposal is shown: {stderr}"
    );
    let r: serde_json::Value =
        serde_json::from_str(stdout.lines().last().expect("json")).expect("json");
    let names: Vec<&str> = r["primitives"]
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    assert_eq!(names, ["go_next"]);
    let ev = lines(&dir.path().join("one_clip_a__state_machine__seed1.jsonl"));
    let d = ev
        .iter()
        .find(|e| e["event"] == "decision")
        .expect("a decision");
    assert_eq!(
        (
            d["proposed"].as_str(),
            d["chosen"].as_str(),
            d["by"].as_str()
        ),
        (Some("pickup"), Some("go_next"), Some("operator"))
    );
}
