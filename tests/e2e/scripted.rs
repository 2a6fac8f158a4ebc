//! The paper's scripted system, as shipped: real plugins loaded from next to the binary.

use crate::common::{root, tether, text};

fn episode(task: &str, seed: u64) -> serde_json::Value {
    let path = root().join("configs/tasks").join(task);
    let out = tether(&[
        "run",
        path.to_str().expect("utf8"),
        "--seed",
        &seed.to_string(),
        "--json",
    ]);
    let (stdout, stderr) = text(&out);
    // 0: routed, 1: ran and failed; anything else could not run the episode.
    assert!(matches!(out.status.code(), Some(0 | 1)), "{task}: {stderr}");
    assert!(
        !stderr.contains("no selector"),
        "the shipped plugins must sit next to the tether binary (`cargo build --workspace`, which `make test` runs): {stderr}"
    );
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("{task}: {e}: {stdout} {stderr}"))
}

#[test]
fn the_state_machine_completes_one_two_and_three_clip_episodes() {
    // The default task routes with the learned `route` and the shipped model; the others with
    // `route_scripted`.
    for (task, clips, route) in [
        ("one_clip_a.toml", 1, "route_scripted"),
        ("two_clips_a.toml", 2, "route_scripted"),
        ("three_clips_a.toml", 3, "route"),
    ] {
        let r = episode(task, 1);
        assert!(r["success"].is_boolean(), "{task}: {r}");
        assert_eq!(r["backend"], "sim", "{task}: the default backend");
        assert_eq!(
            r["routed"].as_array().map(Vec::len),
            Some(clips),
            "{task}: a verdict per clip"
        );
        let names: Vec<&str> = r["primitives"]
            .as_array()
            .expect("list")
            .iter()
            .filter_map(|p| p["name"].as_str())
            .collect();
        assert_eq!(
            names.iter().filter(|n| **n == "go_next").count(),
            clips,
            "{task}: one go_next per clip: {names:?}"
        );
        assert!(
            names.starts_with(&["pickup", route, route, "go_next"]),
            "{task}: {names:?}"
        );
        assert_eq!(
            names.iter().filter(|n| **n == "perturb").count(),
            clips - 1,
            "{task}: perturb before each later pickup"
        );
        assert_ne!(r["failure_class"], "plugin_error", "{task}: {r}");
    }
}

#[test]
fn scripted_episodes_replay_exactly() {
    assert_eq!(
        episode("two_clips_b.toml", 4),
        episode("two_clips_b.toml", 4)
    );
}

#[test]
fn render_writes_the_four_camera_views() {
    let dir = tempfile::tempdir().expect("temp");
    let task = root().join("configs/tasks/three_clips_a.toml");
    let out = tether(&[
        "render",
        task.to_str().expect("utf8"),
        "--seed",
        "2",
        "--out",
        dir.path().to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    for name in ["wrist45", "wrist225", "top", "side"] {
        let bytes = std::fs::read(dir.path().join(format!("{name}.png")))
            .unwrap_or_else(|e| panic!("{name}.png: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{name}.png is a PNG");
    }
}

#[test]
fn render_at_shows_any_moment_of_the_episode_tether_run_runs() {
    let dir = tempfile::tempdir().expect("temp");
    let task = root().join("configs/tasks/two_clips_b.toml");
    let out = tether(&[
        "render",
        task.to_str().expect("utf8"),
        "--seed",
        "4",
        "--at",
        "0,6",
        "--strip",
        dir.path().join("episode.png").to_str().expect("utf8"),
        "--out",
        dir.path().to_str().expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    // The replay is the episode `tether run` runs from that seed, to the bit.
    let run = episode("two_clips_b.toml", 4);
    let digest = run["state_digest"].as_str().expect("digest");
    assert!(
        stdout.contains(&format!("state digest {digest}")),
        "{stdout}"
    );
    for name in ["wrist45", "wrist225", "top", "side"] {
        let start = std::fs::read(dir.path().join(format!("t0.0_{name}.png"))).expect("t0");
        let later = std::fs::read(dir.path().join(format!("t6.0_{name}.png"))).expect("t6");
        assert_eq!(&later[1..4], b"PNG");
        if name != "side" {
            assert_ne!(start, later, "{name}: the arm moved in 6 s");
        }
    }
    // The picture of the whole episode: one labelled tile per decision.
    let strip = std::fs::read(dir.path().join("episode.png")).expect("episode.png");
    assert_eq!(&strip[1..4], b"PNG");
    let decisions = run["primitives"].as_array().map_or(0, |p| p.len());
    assert!(decisions >= 4, "{run}");
    // A moment after the end is refused with the episode's length.
    let late = tether(&[
        "render",
        task.to_str().expect("utf8"),
        "--seed",
        "4",
        "--at",
        "9999",
        "--out",
        dir.path().to_str().expect("utf8"),
    ]);
    assert_eq!(late.status.code(), Some(2));
    assert!(
        text(&late).1.contains("the episode lasted"),
        "{}",
        text(&late).1
    );
}

#[test]
fn eval_runs_a_layout_under_another_tasks_host_tables_and_the_expert() {
    // one_clip_a's own tables route with route_scripted; under the default task's tables the
    // state machine routes its clip with the learned route, and the rows still name one_clip_a.
    let tmp = tempfile::tempdir().expect("temp");
    let out = tether(&[
        "eval",
        root()
            .join("configs/tasks/one_clip_a.toml")
            .to_str()
            .expect("utf8"),
        "--host-tables",
        root()
            .join("configs/tasks/three_clips_a.toml")
            .to_str()
            .expect("utf8"),
        "--selectors",
        "state_machine,expert",
        "--trials",
        "1",
        "--out",
        tmp.path().to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    let trials = std::fs::read_to_string(tmp.path().join("trials.csv")).expect("trials");
    let row = trials.lines().nth(1).expect("one trial");
    assert!(row.starts_with("one_clip_a,state_machine,"), "{trials}");
    assert!(
        row.contains(" route") && !row.contains("route_scripted"),
        "{trials}"
    );
    // The simulated expert is evaluated like a selector; it never moves on with its clip
    // unrouted.
    let expert = trials.lines().nth(2).expect("the expert's trial");
    assert!(expert.starts_with("one_clip_a,expert,"), "{trials}");
    assert!(!expert.contains("go_next_unrouted"), "{trials}");
    // primitives.csv says how often each primitive left its clip routed: the expert's
    // go_next always did (it moves on only then), and a route right after the pickup is counted.
    let prims = std::fs::read_to_string(tmp.path().join("primitives.csv")).expect("primitives");
    let rows: Vec<Vec<&str>> = prims
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let go_next: Vec<&Vec<&str>> = rows
        .iter()
        .filter(|r| r[0] == "expert" && r[1] == "go_next")
        .collect();
    assert!(!go_next.is_empty(), "{prims}");
    assert!(go_next.iter().all(|r| r[4] == r[6]), "{prims}");
    assert!(
        rows.iter()
            .any(|r| r[0] == "state_machine" && r[1] == "route" && r[2] == "pickup" && r[3] == "0"),
        "{prims}"
    );
}

#[test]
fn the_expert_routes_with_the_primitive_it_is_given_and_refuses_a_missing_one() {
    let tmp = tempfile::tempdir().expect("temp");
    let task = root().join("configs/tasks/one_clip_a.toml");
    let eval = |route: &str| {
        tether(&[
            "eval",
            task.to_str().expect("utf8"),
            "--selectors",
            "expert",
            "--expert-route",
            route,
            "--trials",
            "1",
            "--out",
            tmp.path().to_str().expect("utf8"),
        ])
    };
    let out = eval("route_scripted");
    assert!(out.status.success(), "{}", text(&out).1);
    let trials = std::fs::read_to_string(tmp.path().join("trials.csv")).expect("trials");
    let row = trials.lines().nth(1).expect("the expert's trial");
    assert!(row.starts_with("one_clip_a,expert,"), "{trials}");
    assert!(row.contains("route_scripted"), "{trials}");
    let out = eval("route_nowhere");
    assert!(!out.status.success());
    let err = text(&out).1;
    assert!(
        err.contains("route_nowhere") && err.contains("tether plugins"),
        "{err}"
    );
}
