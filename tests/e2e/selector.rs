//! High-level demonstrations end to end: `tether collect selector` runs the simulated expert
//! with the real plugins (the shipped learned route among them) and writes the decision and
//! the 5 Hz datasets that training and LeRobot read.

use std::path::Path;

use crate::common::{root, tether, text};
use crate::datasets::{lerobot_reads, python};

fn collect_args(out: &Path, episodes: usize, seed: u64, resume: bool) -> Vec<String> {
    let task = root().join("configs/tasks/three_clips_a.toml");
    let mut args: Vec<String> = ["collect", "selector", "--episodes"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend([
        episodes.to_string(),
        "--seed".into(),
        seed.to_string(),
        "--clips".into(),
        "1,2".into(),
        "--task".into(),
        task.to_string_lossy().into_owned(),
        "--out".into(),
        out.to_string_lossy().into_owned(),
    ]);
    if resume {
        args.push("--resume".into());
    }
    args
}

fn collect(out: &Path, episodes: usize, seed: u64) -> std::process::Output {
    let args = collect_args(out, episodes, seed, false);
    tether(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn episodes_in(dataset: &Path) -> u64 {
    std::fs::read_to_string(dataset.join("meta/info.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["total_episodes"].as_u64())
        .unwrap_or(0)
}

/// Killed mid-collection and resumed (on two threads), the datasets are those of one
/// uninterrupted run on one thread.
#[test]
fn a_killed_collection_resumes_into_the_datasets_of_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().expect("temp");
    let whole = tmp.path().join("whole");
    let out = collect(&whole, 3, 11);
    assert!(out.status.success(), "{}", text(&out).1);
    let part = tmp.path().join("part");
    kill_after_first_episode(&collect_args(&part, 3, 11, false), &part.join("flat"));
    // A plain collect into it is refused with the way out; --resume completes it.
    let refused = collect(&part, 3, 11);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        text(&refused).1.contains("--resume"),
        "{}",
        text(&refused).1
    );
    // Resumed on two threads (each with its own models), it is the one-thread dataset still.
    let mut args = collect_args(&part, 3, 11, true);
    args.extend(["--jobs".into(), "2".into()]);
    let resumed = tether(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(resumed.status.success(), "{}", text(&resumed).1);
    assert_same_datasets(&whole, &part, "resumed on two threads");
}

/// Runs `tether ARGS` and kills it once `dataset` lists an episode (within 2 minutes).
fn kill_after_first_episode(args: &[String], dataset: &Path) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tether"))
        .args(args)
        .env_remove("TETHER_PLUGIN_PATH")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let start = std::time::Instant::now();
    while episodes_in(dataset) < 1 && start.elapsed() < std::time::Duration::from_secs(120) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().expect("kill");
    let _ = child.wait();
    assert!(episodes_in(dataset) >= 1, "no episode within 2 minutes");
}

/// Both datasets of collection `b` are byte for byte those of `a`.
fn assert_same_datasets(a: &Path, b: &Path, how: &str) {
    for d in ["selector", "flat"] {
        assert!(
            tether_dataset::contents(&a.join(d)).expect("read")
                == tether_dataset::contents(&b.join(d)).expect("read"),
            "{d}: the dataset {how} differs from the uninterrupted one"
        );
    }
}

/// A copy of the default task with three primitives per clip: the expert's pickup, route and
/// go_next leave no room for a retry, so most two-clip attempts fail on the budget.
fn tight_task(dir: &Path) -> std::path::PathBuf {
    let task = dir.join("tight.toml");
    let text_of = std::fs::read_to_string(root().join("configs/tasks/three_clips_a.toml"))
        .expect("task")
        .replace("primitives_per_clip = 10", "primitives_per_clip = 3");
    std::fs::write(&task, text_of).expect("write");
    task
}

/// `tether collect selector` of `episodes` two-clip episodes on `task`, seed 5.
fn tight_args(task: &Path, out: &Path, episodes: usize, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = ["collect", "selector", "--seed", "5", "--clips", "2"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend([
        "--episodes".into(),
        episodes.to_string(),
        "--task".into(),
        task.to_string_lossy().into_owned(),
        "--models".into(),
        root().join("models/route").to_string_lossy().into_owned(),
        "--out".into(),
        out.to_string_lossy().into_owned(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// With `--keep-failed`, the episodes the expert did not route are in the selector dataset
/// flagged `tether/success = false`, the flat dataset and the routed episodes are those of the
/// same collection without it, and the training loader leaves the failed ones out unless told.
#[test]
fn kept_failed_episodes_are_flagged_and_left_out_of_the_flat_dataset() {
    let tmp = tempfile::tempdir().expect("temp");
    let task = tight_task(tmp.path());
    let run = |out: &Path, keep: bool| {
        let extra: &[&str] = if keep { &["--keep-failed"] } else { &[] };
        let args = tight_args(&task, out, 1, extra);
        let o = tether(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o).1);
        serde_json::from_str::<serde_json::Value>(
            &std::fs::read_to_string(out.join("collect_report.json")).expect("report"),
        )
        .expect("json")
    };
    let kept = tmp.path().join("kept");
    let report = run(&kept, true);
    let failed = report["kept_failed"].as_u64().unwrap_or(0);
    let dropped: u64 = report["dropped"]
        .as_object()
        .map(|m| m.values().filter_map(|v| v.as_u64()).sum())
        .unwrap_or(0);
    assert!(failed >= 1 && failed == dropped, "{report}");
    assert_eq!(episodes_in(&kept.join("selector")), 1 + failed);
    assert_eq!(episodes_in(&kept.join("flat")), 1);
    let plain = tmp.path().join("plain");
    let plain_report = run(&plain, false);
    assert_eq!(plain_report["kept_failed"], 0, "{plain_report}");
    assert_eq!(
        plain_report["attempts"], report["attempts"],
        "{plain_report}"
    );
    // Every file but info.json, which names the command and the collection's progress.
    let files = |d: &Path| {
        let mut c = tether_dataset::contents(d).expect("read");
        c.remove(Path::new("meta/info.json"));
        c
    };
    assert!(
        files(&kept.join("flat")) == files(&plain.join("flat")),
        "--keep-failed changed the flat dataset"
    );
    let script = r#"
import json, sys
import pyarrow.parquet as pq, glob
from tether_train.train_selector import load_selector
kept, plain = sys.argv[1], sys.argv[2]
meta = pq.read_table(sorted(glob.glob(kept + "/meta/episodes/*/*.parquet"))[0]).to_pydict()
routed = [e for e, ok in zip(meta["episode_index"], meta["tether/success"]) if ok]
a = load_selector(kept, ("wrist45",))
b = load_selector(plain, ("wrist45",))
c = load_selector(kept, ("wrist45",), include_failed=True)
print(json.dumps({"success": meta["tether/success"], "routed": routed,
                  "same_routed_rows": bool((a.label == b.label).all() and (a.history == b.history).all()
                                           and (a.images["wrist45"] == b.images["wrist45"]).all()),
                  "rows": [len(a), len(b), len(c)], "episodes": [a.episodes, c.episodes]}))
"#;
    let o = python(&[
        "-c",
        script,
        kept.join("selector").to_str().expect("utf8"),
        plain.join("selector").to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let seen: serde_json::Value = serde_json::from_str(text(&o).0.trim()).expect("json");
    let flags = seen["success"].as_array().cloned().unwrap_or_default();
    assert_eq!(flags.len() as u64, 1 + failed, "{seen}");
    assert_eq!(
        flags.iter().filter(|f| f.as_bool() == Some(false)).count() as u64,
        failed,
        "{seen}"
    );
    assert_eq!(seen["same_routed_rows"], true, "{seen}");
    assert_eq!(
        seen["episodes"],
        serde_json::json!([1, 1 + failed]),
        "{seen}"
    );
    let rows = seen["rows"].as_array().cloned().unwrap_or_default();
    assert!(
        rows[0] == rows[1] && rows[2].as_u64() > rows[0].as_u64(),
        "{seen}"
    );
}

/// A `--keep-failed` collection killed after its first written episode and resumed is the
/// uninterrupted one: the selector dataset's failed episodes do not confuse the resume.
#[test]
fn a_killed_keep_failed_collection_resumes_into_the_uninterrupted_one() {
    let tmp = tempfile::tempdir().expect("temp");
    let task = tight_task(tmp.path());
    let whole = tmp.path().join("whole");
    let args = tight_args(&task, &whole, 2, &["--keep-failed"]);
    let out = tether(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", text(&out).1);
    let part = tmp.path().join("part");
    kill_after_first_episode(
        &tight_args(&task, &part, 2, &["--keep-failed"]),
        &part.join("selector"),
    );
    let resumed = tether(
        &tight_args(&task, &part, 2, &["--keep-failed", "--resume"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(resumed.status.success(), "{}", text(&resumed).1);
    assert_same_datasets(&whole, &part, "resumed with --keep-failed");
}

/// Checks, in Python over pyarrow as a training loader reads them, what every row promises;
/// prints a summary.
const CHECK: &str = r#"
import json, math, sys
import pyarrow.parquet as pq
from pathlib import Path
root = Path(sys.argv[1])
sel_info = json.loads((root / "selector/meta/info.json").read_text())
flat_info = json.loads((root / "flat/meta/info.json").read_text())
voc = sel_info["tether"]["vocabulary"]
assert voc == ["pickup", "route", "perturb", "go_next"], voc
summary = {"episodes": 0, "decisions": 0, "relabelled": 0, "flat_steps": 0, "max_twist_error": 0.0}
for f in sorted((root / "selector/data").glob("*/*.parquet")):
    t = pq.read_table(f).to_pydict()
    n = len(t["action"])
    summary["episodes"] += 1
    decisions = [i for i in range(n) if not t["relabelled"][i]]
    summary["decisions"] += len(decisions)
    summary["relabelled"] += n - len(decisions)
    clips = t["observation.clip_count"][0]
    per_clip = {}
    prev = -1
    for i in decisions:
        # 3-5 frames before a decision (fewer only when the last decision was that recent)
        # carry its label, history and clip, and are flagged.
        run = list(range(prev + 1, i))
        assert len(run) <= 5, (f, i, run)
        for j in run:
            for k in ("action", "observation.history", "observation.history_outcome", "observation.clip_index"):
                assert t[k][j] == t[k][i], (f, j, k)
        prev = i
        c = t["observation.clip_index"][i]
        seen = per_clip.setdefault(c, [])
        tokens = [int(x) for x in t["observation.history"][i]]
        # Right-aligned, 0 = padding: the last slot is the latest primitive on this clip.
        want = ([0] * 6 + [v + 1 for v in seen])[-6:]
        assert tokens == want, (f, i, tokens, want)
        # How each of them ended, in the same slots: 1 succeeded, 2 not, 0 padding.
        ended = [int(x) for x in t["observation.history_outcome"][i]]
        assert [e == 0 for e in ended] == [h == 0 for h in tokens], (f, i, ended, tokens)
        assert set(ended) <= {0, 1, 2}, (f, i, ended)
        summary["outcomes"] = summary.get("outcomes", 0) + sum(e != 0 for e in ended)
        seen.append(t["action"][i])
        assert 0 <= t["action"][i] < 4
    labels = [voc[t["action"][i]] for i in decisions]
    # The expert moves on once per clip, the last go_next ends the episode.
    assert labels.count("go_next") == clips and labels[-1] == "go_next", labels
    assert sorted(per_clip) == list(range(clips)), per_clip
    assert t["next.done"][-1] and not any(t["next.done"][:-1])
for f in sorted((root / "flat/data").glob("*/*.parquet")):
    t = pq.read_table(f).to_pydict()
    n = len(t["action"])
    summary["flat_steps"] += n
    ts = t["timestamp"]
    assert all(abs(ts[k] - 0.2 * k) < 1e-4 for k in range(n)), ts[:5]
    prims = set(t["primitive"])
    assert {1, 2, 4} <= prims, prims  # pickup, route and go_next all ran, moves included
    for k in range(n - 1):
        x, y, z, yaw = t["observation.state"][k]
        x1, y1, z1, yaw1 = t["observation.state"][k + 1]
        vx, vy, vz, wz, g = t["action"][k]
        # The gripper-frame twist held for one period takes the TCP to the next step's pose.
        c, s = math.cos(yaw), math.sin(yaw)
        err = max(abs(x + 0.2 * (c * vx - s * vy) - x1), abs(y + 0.2 * (s * vx + c * vy) - y1),
                  abs(z + 0.2 * vz - z1), abs((yaw + 0.2 * wz - yaw1 + math.pi) % (2 * math.pi) - math.pi))
        summary["max_twist_error"] = max(summary["max_twist_error"], err)
        assert g == t["observation.gripper"][k + 1], (f, k)
    assert t["next.done"][-1]
summary["info"] = [sel_info["total_episodes"], flat_info["total_episodes"], sel_info["total_frames"], flat_info["total_frames"]]
print(json.dumps(summary))
"#;

#[test]
fn the_expert_writes_decisions_with_their_history_and_the_whole_episode_at_5_hz() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("hl");
    let out = collect(&data, 2, 4);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(text(&out).0.contains("2 episodes"), "{}", text(&out).0);
    let check = python(&["-c", CHECK, data.to_str().expect("utf8")]);
    assert!(check.status.success(), "{}", text(&check).1);
    let seen: serde_json::Value = serde_json::from_str(text(&check).0.trim()).expect("json");
    assert_eq!(seen["episodes"], 2, "{seen}");
    assert!(
        seen["relabelled"].as_u64() > Some(seen["decisions"].as_u64().unwrap_or(0)),
        "about 3-5 relabelled frames per decision: {seen}"
    );
    assert!(seen["max_twist_error"].as_f64() < Some(1e-5), "{seen}");
    assert_eq!(
        seen["info"],
        serde_json::json!([
            2,
            2,
            seen["decisions"].as_u64().unwrap_or(0) + seen["relabelled"].as_u64().unwrap_or(0),
            seen["flat_steps"]
        ]),
        "{seen}"
    );
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("collect_report.json")).expect("report"),
    )
    .expect("json");
    assert_eq!(report["episodes"], 2, "{report}");
    for d in ["selector", "flat"] {
        lerobot_reads(&data.join(d), 2, "route the cable through every clip");
    }

    // The same seed gives the same datasets, byte for byte.
    let again = tmp.path().join("again");
    let out = collect(&again, 2, 4);
    assert!(out.status.success(), "{}", text(&out).1);
    for d in ["selector", "flat"] {
        assert!(
            tether_dataset::contents(&data.join(d)).expect("read")
                == tether_dataset::contents(&again.join(d)).expect("read"),
            "{d} differs between two runs of one command"
        );
    }
}

#[test]
fn a_missing_primitive_is_named_before_anything_runs() {
    let tmp = tempfile::tempdir().expect("temp");
    let out = tether(&[
        "collect",
        "selector",
        "--episodes",
        "1",
        "--route",
        "route_teleported",
        "--task",
        root()
            .join("configs/tasks/three_clips_a.toml")
            .to_str()
            .expect("utf8"),
        "--out",
        tmp.path().join("x").to_str().expect("utf8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out).1.contains("route_teleported"),
        "{}",
        text(&out).1
    );
    assert!(!tmp.path().join("x").exists(), "nothing written");
}

#[test]
fn collect_train_and_run_the_learned_hierarchy() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("hl");
    let out = collect(&data, 2, 7);
    assert!(out.status.success(), "{}", text(&out).1);
    let encoder = root().join("models/route");
    let selector_data = data.join("selector");
    // The paper's head, one that also reads how the history's primitives ended, and one whose
    // wrist225 features come from an encoder trained with it (beside the route's encoder).
    let own: &[&str] = &["--outcomes", "--own-encoder", "wrist225"];
    for (i, extra) in [&[][..], &["--outcomes"][..], own].into_iter().enumerate() {
        let models = tmp.path().join(format!("models-{i}"));
        let mut args = vec![
            "-m",
            "tether_train",
            "selector",
            "--data",
            selector_data.to_str().expect("utf8"),
            "--encoder",
            encoder.to_str().expect("utf8"),
            "--out",
            models.to_str().expect("utf8"),
            "--config",
            "tiny",
            "--threads",
            "1",
        ];
        args.extend(extra);
        let train = python(&args);
        assert!(train.status.success(), "{}", text(&train).1);
        for f in [
            "selector_head.onnx",
            "selector_head.toml",
            "encoder.onnx",
            "encoder.toml",
            "route_head.onnx",
        ] {
            assert!(
                models.join(f).is_file(),
                "{f} missing from the models directory"
            );
        }
        let manifest = std::fs::read_to_string(models.join("selector_head.toml")).expect("read");
        assert_eq!(
            manifest.contains("\"history_outcome\""),
            !extra.is_empty(),
            "{extra:?}: {manifest}"
        );
        if i == 0 {
            check_refuses_models_that_do_not_fit(&models, tmp.path());
        }
        if extra == own {
            assert!(models.join("selector_encoder.onnx").is_file());
            assert!(
                manifest.contains("\"selector_encoder\""),
                "the head reads wrist225 from its own encoder: {manifest}"
            );
            check_refuses_an_own_encoder_that_is_not_the_heads(&models, tmp.path());
        }
        // The host loads the directory (both heads, one encoder for the three cameras) and the
        // learned selector drives a whole episode with the learned route.
        let task = root().join("configs/tasks/one_clip_a.toml");
        let run = tether(&[
            "run",
            task.to_str().expect("utf8"),
            "--selector",
            "learned",
            "--models",
            models.to_str().expect("utf8"),
            "--seed",
            "1",
            "--json",
        ]);
        let (stdout, stderr) = text(&run);
        assert!(
            matches!(run.status.code(), Some(0 | 1)),
            "{extra:?}: the episode ran: {stderr}"
        );
        let record: serde_json::Value =
            serde_json::from_str(stdout.trim().lines().last().unwrap_or("")).expect("json");
        assert_eq!(record["selector"], "learned", "{record}");
        let ran = record["primitives"].as_array().cloned().unwrap_or_default();
        assert!(!ran.is_empty(), "{record}");
        for p in &ran {
            let name = p["name"].as_str().unwrap_or("");
            assert!(
                ["pickup", "route", "perturb", "go_next"].contains(&name),
                "{name} from {record}"
            );
        }
    }
}

/// `tether check` refuses a head beside an own encoder other than the one it was trained with.
fn check_refuses_an_own_encoder_that_is_not_the_heads(models: &Path, tmp: &Path) {
    let dir = tmp.join("models-own");
    models_with(models, &dir, "selector_head.toml", |t| {
        let at = t
            .find("own_encoder_sha256 = \"")
            .expect("own sha in manifest")
            + 22;
        format!("{}{}{}", &t[..at], "0".repeat(64), &t[at + 64..])
    });
    let task = root().join("configs/tasks/three_clips_a.toml");
    let out = tether(&[
        "check",
        task.to_str().expect("utf8"),
        "--models",
        dir.to_str().expect("utf8"),
    ]);
    let err = text(&out).1;
    assert_eq!(out.status.code(), Some(2), "{err}");
    for w in [
        "selector_head.toml",
        "trained together with an encoder",
        "selector_encoder.onnx",
    ] {
        assert!(err.contains(w), "{w:?} not in {err}");
    }
}

/// Copies a models directory with one manifest's text changed.
fn models_with(from: &Path, to: &Path, file: &str, edit: impl Fn(&str) -> String) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read models") {
        let p = e.expect("entry").path();
        let name = p
            .file_name()
            .expect("name")
            .to_str()
            .expect("utf8")
            .to_string();
        if name == file {
            let text = std::fs::read_to_string(&p).expect("read manifest");
            let changed = edit(&text);
            assert_ne!(changed, text, "the edit of {file} changed nothing");
            std::fs::write(to.join(&name), changed).expect("write");
        } else if p.is_file() {
            std::fs::copy(&p, to.join(&name)).expect("copy");
        }
    }
}

/// A doctored models directory: what is wrong, the manifest edited, the edit, what the
/// refusal must say.
type Doctored = (
    &'static str,
    &'static str,
    fn(&str) -> String,
    &'static [&'static str],
);

/// `tether check` with a models directory: a selector head whose vocabulary names a primitive
/// no plugin provides, one whose cameras no encoder encodes, and one trained on another encoder
/// are refused, each naming the manifest and what to do.
fn check_refuses_models_that_do_not_fit(models: &Path, tmp: &Path) {
    let task = root().join("configs/tasks/three_clips_a.toml");
    let check = |dir: &Path| {
        tether(&[
            "check",
            task.to_str().expect("utf8"),
            "--models",
            dir.to_str().expect("utf8"),
        ])
    };
    let ok = check(models);
    assert!(ok.status.success(), "{}", text(&ok).1);
    assert!(text(&ok).0.contains("selector_head"), "{}", text(&ok).0);
    let cases: [Doctored; 3] = [
        (
            "vocabulary",
            "selector_head.toml",
            |t| t.replace("\"perturb\"", "\"perturb_wide\""),
            &["selector_head.toml", "perturb_wide", "tether plugins"],
        ),
        (
            "cameras",
            "encoder.toml",
            |t| {
                t.replace("\"side\",", "")
                    .replace(", \"side\"", "")
                    .replace("\"side\"", "")
            },
            &["selector_head.toml", "\"side\"", "encoder"],
        ),
        (
            "encoder",
            "selector_head.toml",
            |t| {
                let at = t.find("encoder_sha256 = \"").expect("sha in manifest") + 18;
                format!("{}{}{}", &t[..at], "0".repeat(64), &t[at + 64..])
            },
            &["selector_head.toml", "SHA-256", "retrain the head"],
        ),
    ];
    for (what, file, edit, want) in cases {
        let dir = tmp.join(format!("models-{what}"));
        models_with(models, &dir, file, edit);
        let out = check(&dir);
        let err = text(&out).1;
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        for w in want {
            assert!(err.contains(w), "{what}: {w:?} not in {err}");
        }
    }
}
