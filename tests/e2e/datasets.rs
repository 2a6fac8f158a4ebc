//! Datasets as their readers see them: `tether collect` output that pyarrow, the training
//! loader and LeRobot (where installed) read, that a kill at any moment leaves usable, and
//! that `--resume` completes into the dataset an uninterrupted run writes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{root, tether, text};

/// Runs the training package's interpreter with `args`.
pub fn python(args: &[&str]) -> Output {
    tether_inference::python::with_training(&root().join("training"))
        .args(args)
        .output()
        .expect("python3 runs (pip install -r training/requirements.txt)")
}

/// What pyarrow and the training loader see in a dataset: listed episodes, their rows, the
/// data files on disk, info's totals, the training rows, the task as pandas would index it.
pub fn inspect(dir: &Path) -> serde_json::Value {
    let script = r#"
import json, sys
import pyarrow.parquet as pq
from pathlib import Path
from tether_train.data import read_info, episode_files, load_route
root = Path(sys.argv[1])
info = read_info(root)
files = episode_files(root, info)
rows = sum(pq.read_table(p).num_rows for _, p in files)
d = load_route(root, ("wrist45", "wrist225"))
tasks = pq.read_table(root / "meta" / "tasks.parquet")
print(json.dumps({"listed": len(files), "rows": rows, "info_episodes": info["total_episodes"],
                  "info_frames": info["total_frames"], "train_rows": len(d),
                  "data_files": len(list((root / "data").glob("*/*.parquet"))),
                  "task_index_columns": tasks.schema.pandas_metadata["index_columns"],
                  "tasks": tasks.column("task").to_pylist()}))
"#;
    let out = python(&["-c", script, dir.to_str().expect("utf8")]);
    assert!(
        out.status.success(),
        "pyarrow could not read {}: {}",
        dir.display(),
        text(&out).1
    );
    serde_json::from_str(text(&out).0.trim()).expect("json")
}

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    tether_dataset::contents(root).expect("readable")
}

fn collect(out: &Path, episodes: usize, resume: bool) -> Output {
    collect_on(out, episodes, resume, 1)
}

/// `collect` with `jobs` threads.
fn collect_on(out: &Path, episodes: usize, resume: bool, jobs: usize) -> Output {
    let (n, j) = (episodes.to_string(), jobs.to_string());
    let mut args = vec![
        "collect",
        "route",
        "--episodes",
        &n,
        "--seed",
        "9",
        "--jobs",
        &j,
    ];
    if resume {
        args.push("--resume");
    }
    args.extend(["--out", out.to_str().expect("utf8")]);
    tether(&args)
}

/// The kept demonstrations a `tether collect route` report counts: summed over the two
/// kinds, and over the clips.
fn kept_in_report(stdout: &str) -> (usize, usize) {
    let kept = |pair: &str| -> usize {
        pair.split('/')
            .next()
            .and_then(|k| k.trim().parse().ok())
            .unwrap_or_else(|| panic!("no kept count in {pair:?}: {stdout}"))
    };
    let after = |label: &str| -> &str {
        stdout
            .split(label)
            .nth(1)
            .unwrap_or_else(|| panic!("no {label:?} in {stdout}"))
    };
    let by_kind = kept(after("kept insertion ")) + kept(after(", recovery "));
    let by_clip = after("by clip: ")
        .split(';')
        .next()
        .unwrap_or_default()
        .split(", ")
        .map(|c| kept(c.rsplit(' ').next().unwrap_or_default()))
        .sum();
    (by_kind, by_clip)
}

fn total_episodes(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("meta/info.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["total_episodes"].as_u64())
        .unwrap_or(0)
}

fn spawn_collect(out: &Path) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_tether"))
        .args([
            "collect",
            "route",
            "--episodes",
            "500",
            "--seed",
            "9",
            "--out",
        ])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn")
}

/// Killed mid-collection, the dataset lists every complete episode, holds no data file its
/// tables do not list, and `--resume` turns it into exactly the dataset one run writes.
#[test]
fn a_killed_collection_keeps_its_episodes_and_resumes_into_the_uninterrupted_dataset() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("data");
    let mut child = spawn_collect(&data);
    let start = Instant::now();
    while total_episodes(&data) < 2 {
        assert!(start.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    let seen = inspect(&data);
    let listed = seen["listed"].as_u64().unwrap_or(0);
    assert!((2..6).contains(&listed), "{seen}");
    assert_eq!(seen["data_files"], listed, "an unlisted data file: {seen}");
    assert_eq!(seen["info_episodes"], listed, "{seen}");
    assert_eq!(seen["task_index_columns"], serde_json::json!(["task"]));
    assert_eq!(
        seen["tasks"],
        serde_json::json!(["route the cable into the clip"])
    );

    let out = collect(&data, 6, false);
    assert!(!out.status.success());
    assert!(text(&out).1.contains("--resume"), "{}", text(&out).1);
    let out = collect(&data, 6, true);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(text(&out).0.contains("6 episodes"), "{}", text(&out).0);
    let whole = tmp.path().join("whole");
    let out = collect(&whole, 6, false);
    assert!(out.status.success(), "{}", text(&out).1);
    let (a, b) = (files(&data), files(&whole));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the same files"
    );
    for (p, bytes) in &a {
        assert!(
            *bytes == b[p],
            "{} differs from the uninterrupted run's",
            p.display()
        );
    }
    lerobot_reads(&data, 6, "route the cable into the clip");

    // A collection that ends in the middle of a layout's demonstrations (seed 9: episodes 2-4
    // come from the fourth layout), extended later, is the uninterrupted one too; so is one
    // whose attempts ran on two threads, from the start or in the extension.
    let part = tmp.path().join("part");
    let out = collect(&part, 3, false);
    assert!(out.status.success(), "{}", text(&out).1);
    assert_eq!(
        kept_in_report(&text(&out).0),
        (3, 3),
        "the report's kept counts (by kind, by clip) are not the 3 episodes written: {}",
        text(&out).0
    );
    let out = collect_on(&part, 6, true, 2);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(
        files(&part) == b,
        "extended from 3 to 6 episodes on two threads, it differs from one run of 6"
    );
    let threads = tmp.path().join("threads");
    let out = collect_on(&threads, 6, false, 2);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(
        files(&threads) == b,
        "collected on two threads, it differs from one thread's"
    );
}

/// Killed in its first moments, a collection leaves no directory, or one that resumes: never
/// one that neither a new collection nor `--resume` accepts.
#[test]
fn a_collection_killed_at_once_leaves_nothing_in_the_way() {
    let tmp = tempfile::tempdir().expect("temp");
    for (i, delay_ms) in [0u64, 3, 10, 30, 100].into_iter().enumerate() {
        let data = tmp.path().join(format!("data{i}"));
        let mut child = spawn_collect(&data);
        std::thread::sleep(Duration::from_millis(delay_ms));
        child.kill().expect("SIGKILL");
        child.wait().expect("reaped");
        let resume = data.join("meta/info.json").is_file();
        assert!(
            resume || !data.exists(),
            "killed after {delay_ms} ms: {} is neither absent nor a dataset",
            data.display()
        );
        let out = collect(&data, 1, resume);
        assert!(
            out.status.success(),
            "killed after {delay_ms} ms, then collect (resume {resume}): {}",
            text(&out).1
        );
    }
}

/// LeRobot, where an interpreter has it (`TETHER_LEROBOT_PYTHON`, else the training one),
/// reads every step with its task string `task`.
pub fn lerobot_reads(dir: &Path, episodes: usize, task: &str) {
    let script = r#"
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/tether", root=sys.argv[1])
print(json.dumps({"episodes": ds.num_episodes, "frames": ds.num_frames, "len": len(ds),
                  "task": ds[0]["task"], "last": ds[len(ds) - 1]["task"]}))
"#;
    let interpreter = std::env::var("TETHER_LEROBOT_PYTHON")
        .unwrap_or_else(|_| tether_inference::python::interpreter());
    let has = Command::new(&interpreter)
        .args(["-c", "import lerobot"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has {
        eprintln!("LeRobot not installed for {interpreter}: its check skipped (pyarrow's ran)");
        return;
    }
    let out = Command::new(&interpreter)
        .args(["-c", script, dir.to_str().expect("utf8")])
        .env("HF_HUB_OFFLINE", "1")
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "LeRobot could not read it: {}",
        text(&out).1
    );
    let seen: serde_json::Value = serde_json::from_str(text(&out).0.trim()).expect("json");
    assert_eq!(seen["episodes"], episodes, "{seen}");
    assert_eq!(seen["len"], seen["frames"], "{seen}");
    assert_eq!(seen["task"], task, "{seen}");
    assert_eq!(seen["last"], task, "{seen}");
}

/// What the dataset at `dir` says about its scenes: the clip index and count columns'
/// values, the collection's metadata, where successful insertions end in the clip's estimated
/// frame (`observation.tcp_in_clip`), and the way the cord comes in (`observation.cord_from`)
/// turned back from the gripper frame into the table's by the TCP yaw: its largest distance
/// from unit length, on the first clip its largest distance from -x (the fixed end's side),
/// on later clips its largest x (the clip before lies behind, toward -x); and of the presses
/// so far (`observation.presses`) the largest first value of an episode, whether any count
/// falls, and the fewest a successful episode ends with.
fn scenes_of(dir: &Path) -> serde_json::Value {
    let script = r#"
import json, math, sys
import pyarrow.parquet as pq
from pathlib import Path
root = Path(sys.argv[1])
idx, cnt = set(), set()
unit, first, later = 0.0, 0.0, -1.0
for p in sorted((root / "data").glob("*/*.parquet")):
    t = pq.read_table(p, columns=["observation.clip_index", "observation.clip_count",
                                  "observation.cord_from", "observation.state"])
    idx |= set(t.column("observation.clip_index").to_pylist())
    cnt |= set(t.column("observation.clip_count").to_pylist())
    for k, (gx, gy), s in zip(*(t.column(c).to_pylist() for c in
                                ["observation.clip_index", "observation.cord_from", "observation.state"])):
        c, n = math.cos(s[3]), math.sin(s[3])
        wx, wy = c * gx - n * gy, n * gx + c * gy
        unit = max(unit, abs(math.hypot(wx, wy) - 1.0))
        if k == 0:
            first = max(first, math.hypot(wx + 1.0, wy))
        else:
            later = max(later, wx)
ok = set()
for p in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
    t = pq.read_table(p, columns=["episode_index", "tether/success"])
    ok |= {e for e, s in zip(*(t.column(c).to_pylist() for c in ["episode_index", "tether/success"])) if s}
ends, last, press_first, press_falls, press_end = [], {}, 0, False, 9
for p in sorted((root / "data").glob("*/*.parquet")):
    cols = ["episode_index", "next.done", "observation.tcp_in_clip", "observation.presses"]
    t = pq.read_table(p, columns=cols)
    for e, d, q, n in zip(*(t.column(c).to_pylist() for c in cols)):
        if e not in last:
            press_first = max(press_first, n)
        elif n < last[e]:
            press_falls = True
        last[e] = n
        if d and e in ok:
            ends.append(q)
            press_end = min(press_end, n)
meta = json.loads((root / "meta" / "info.json").read_text())["tether"]
print(json.dumps({"clip_index": sorted(idx), "clip_count": sorted(cnt),
                  "scenes": meta["scenes"], "command": meta["command"],
                  "cord_from": {"unit": unit, "first": first, "later_x": later},
                  "presses": {"first": press_first, "falls": press_falls, "fewest_at_success": press_end},
                  "ends": {"n": len(ends), "min_x": min((q[0] for q in ends), default=0.0),
                           "max_abs_y": max((abs(q[1]) for q in ends), default=1.0),
                           "max_abs_yaw": max((abs(q[2]) for q in ends), default=9.0)}}))
"#;
    let out = python(&["-c", script, dir.to_str().expect("utf8")]);
    assert!(out.status.success(), "{}", text(&out).1);
    serde_json::from_str(text(&out).0.trim()).expect("json")
}

/// By default the demonstrations come from every clip of sampled three-clip layouts, the
/// clips before routed by the real primitives (the paper's 1442 were recorded on each of its
/// three clips); `--single-clip` records on the single-clip scenes. Each row says its clip.
#[test]
fn route_demonstrations_come_from_every_clip_of_a_layout() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("layouts");
    let out = collect(&data, 8, false);
    assert!(out.status.success(), "{}", text(&out).1);
    let (stdout, _) = text(&out);
    assert!(stdout.contains("by clip: clip 0 "), "{stdout}");
    let seen = scenes_of(&data);
    assert_eq!(seen["scenes"], "layouts_3_clips", "{seen}");
    assert_eq!(seen["clip_count"], serde_json::json!([3]), "{seen}");
    let later = seen["clip_index"]
        .as_array()
        .expect("indices")
        .iter()
        .filter(|i| i.as_u64().unwrap_or(0) > 0)
        .count();
    assert!(later > 0, "no demonstration beyond the first clip: {seen}");
    // Every row says where the cord comes from: behind, from the clip before (or the fixed end).
    let cord = &seen["cord_from"];
    assert!(cord["unit"].as_f64().expect("unit") < 1e-5, "{seen}");
    assert!(cord["first"].as_f64().expect("first") < 1e-5, "{seen}");
    assert!(cord["later_x"].as_f64().expect("later") < 0.0, "{seen}");
    // Every row says where the TCP is in the clip's estimated frame: a successful insertion
    // ends drawn past the clip along its slot, near the axis, the gripper along it.
    let ends = &seen["ends"];
    assert!(ends["n"].as_u64().expect("n") > 0, "{seen}");
    assert!(ends["min_x"].as_f64().expect("x") > 0.03, "{seen}");
    assert!(ends["max_abs_y"].as_f64().expect("y") < 0.025, "{seen}");
    assert!(ends["max_abs_yaw"].as_f64().expect("yaw") < 0.3, "{seen}");
    // Every row counts the presses so far as the route plugin does: none at the start, never
    // fewer later, at least one once the cord is in.
    let presses = &seen["presses"];
    assert_eq!(presses["first"], 0, "{seen}");
    assert_eq!(presses["falls"], false, "{seen}");
    assert!(
        presses["fewest_at_success"].as_u64().expect("n") >= 1,
        "{seen}"
    );
    assert_eq!(
        seen["command"],
        "tether collect route --episodes 8 --seed 9"
    );

    let single = tmp.path().join("single");
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "2",
        "--seed",
        "9",
        "--single-clip",
        "--out",
        single.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    let seen = scenes_of(&single);
    assert_eq!(seen["scenes"], "single_clip", "{seen}");
    assert_eq!(seen["clip_index"], serde_json::json!([0]), "{seen}");
    assert_eq!(seen["clip_count"], serde_json::json!([1]), "{seen}");
    assert_eq!(
        seen["command"],
        "tether collect route --episodes 2 --seed 9 --single-clip"
    );

    // Options that only single-clip scenes have are refused for layouts, naming the flag.
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "2",
        "--fixed-cord",
        "--out",
        tmp.path().join("fixed").to_str().expect("utf8"),
    ]);
    assert!(!out.status.success());
    assert!(text(&out).1.contains("--fixed-cord"), "{}", text(&out).1);
}

/// `--takeover-at press` hands over as the learned route begins to press: the teacher's first
/// step is the learner's own low state and is for training, as is every later step.
#[test]
fn takeovers_at_the_press_label_the_learned_routes_own_state() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("press");
    let models = root().join("models/route");
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--recovery-fraction",
        "0",
        "--takeover",
        models.to_str().expect("utf8"),
        "--takeover-fraction",
        "1",
        "--takeover-at",
        "press",
        "--out",
        data.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    let script = r#"
import json, sys
import pyarrow.parquet as pq
from pathlib import Path
from tether_train.data import read_info, episode_files
root = Path(sys.argv[1])
info = read_info(root)
eps = []
for _, p in episode_files(root, info):
    t = pq.read_table(p, columns=["observation.z", "train"])
    eps.append({"z0": t.column("observation.z")[0].as_py(), "train": t.column("train").to_pylist()})
print(json.dumps({"eps": eps, "command": info["tether"]["command"], "at": info["tether"]["takeover"]["at"]}))
"#;
    let out = python(&["-c", script, data.to_str().expect("utf8")]);
    assert!(out.status.success(), "{}", text(&out).1);
    let seen: serde_json::Value = serde_json::from_str(text(&out).0.trim()).expect("json");
    assert_eq!(seen["at"], "press", "{seen}");
    assert!(
        seen["command"]
            .as_str()
            .is_some_and(|c| c.contains("--takeover-at press")),
        "{seen}"
    );
    let eps = seen["eps"].as_array().expect("episodes");
    let mut at_press = 0;
    for ep in eps {
        let train: Vec<bool> = serde_json::from_value(ep["train"].clone()).expect("bools");
        if train[0] {
            at_press += 1;
            assert!(
                train.iter().all(|t| *t),
                "a step after the press handover is left out: {ep}"
            );
            let z0 = ep["z0"].as_f64().expect("z");
            assert!(
                z0 < 0.021,
                "the first labelled step is {z0} m high, not the learner's press"
            );
        }
    }
    assert!(
        at_press >= 2,
        "{at_press} of {} takeovers handed over at the press",
        eps.len()
    );
}

/// `--takeover MODELS` records the teacher taking over from where the learned route left the
/// arm: the kind is in the episode metadata and the command, the handover lift is not for
/// training, and models that are not there are refused before anything is written.
#[test]
fn takeovers_start_where_the_learned_route_left_the_arm() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("takeover");
    let models = root().join("models/route");
    let models = models.to_str().expect("utf8");
    let args = vec![
        "collect",
        "route",
        "--episodes",
        "3",
        "--seed",
        "3",
        "--recovery-fraction",
        "0",
        "--takeover",
        models,
        "--takeover-fraction",
        "1",
    ];
    let mut first = args.clone();
    first.extend(["--out", data.to_str().expect("utf8")]);
    let out = tether(&first);
    assert!(out.status.success(), "{}", text(&out).1);
    let (stdout, _) = text(&out);
    assert!(stdout.contains("takeover 3/"), "{stdout}");
    assert!(stdout.contains("kept insertion 0/0"), "{stdout}");
    let seen = inspect(&data);
    assert_eq!(seen["listed"], 3, "{seen}");
    let rows = seen["rows"].as_u64().expect("rows");
    let train = seen["train_rows"].as_u64().expect("training rows");
    assert!(
        train > 0 && train < rows,
        "the handover lifts should be the only steps left out: {train} of {rows}"
    );
    let script = r#"
import json, sys
import pyarrow.parquet as pq
from pathlib import Path
root = Path(sys.argv[1])
kinds = []
for p in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
    kinds += pq.read_table(p).column("tether/kind").to_pylist()
meta = json.loads((root / "meta" / "info.json").read_text())["tether"]
print(json.dumps({"kinds": kinds, "command": meta["command"], "takeover": meta["takeover"]}))
"#;
    let out = python(&["-c", script, data.to_str().expect("utf8")]);
    assert!(out.status.success(), "{}", text(&out).1);
    let meta: serde_json::Value = serde_json::from_str(text(&out).0.trim()).expect("json");
    assert_eq!(
        meta["kinds"],
        serde_json::json!(["takeover", "takeover", "takeover"]),
        "{meta}"
    );
    assert!(
        meta["command"]
            .as_str()
            .is_some_and(|c| c.contains("--takeover ") && c.contains("--takeover-fraction 1")),
        "{meta}"
    );
    assert_eq!(meta["takeover"]["fraction"], 1.0, "{meta}");
    // The learned route's ticks are part of each attempt: two threads write the same bytes.
    let two = tmp.path().join("takeover-2-jobs");
    let mut args = args.clone();
    args.extend(["--jobs", "2", "--out", two.to_str().expect("utf8")]);
    let out = tether(&args);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(
        files(&data) == files(&two),
        "two jobs wrote another dataset"
    );

    let missing = tmp.path().join("no-models");
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "1",
        "--takeover",
        missing.to_str().expect("utf8"),
        "--out",
        tmp.path().join("refused").to_str().expect("utf8"),
    ]);
    assert!(!out.status.success(), "missing models were accepted");
    assert!(text(&out).1.contains("no-models"), "{}", text(&out).1);
    assert!(
        !tmp.path().join("refused").join("meta").exists(),
        "a dataset was started"
    );
}
