//! The learned route pipeline end to end: `tether collect route` writes a dataset pyarrow
//! reads, `python -m tether_train route` trains and exports, `tether eval --single-clip` runs
//! the exported models through ONNX Runtime in the `route` plugin.

use crate::common::{root, tether, text};
use crate::datasets::{inspect, python};

#[test]
fn collect_train_and_evaluate_the_learned_route() {
    let tmp = tempfile::tempdir().expect("temp");
    let data = tmp.path().join("data");
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--out",
        data.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out).1);
    assert!(text(&out).0.contains("3 episodes"), "{}", text(&out).0);
    let seen = inspect(&data);
    assert_eq!(seen["listed"], 3);
    assert_eq!(seen["rows"], seen["info_frames"], "{seen}");
    assert!(seen["train_rows"].as_u64().unwrap_or(0) > 10, "{seen}");

    // The same seed gives the same dataset.
    let again = tmp.path().join("again");
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--out",
        again.to_str().expect("utf8"),
    ]);
    assert!(out.status.success());
    let a = std::fs::read(data.join("data/chunk-000/file-002.parquet")).expect("episode 2");
    let b = std::fs::read(again.join("data/chunk-000/file-002.parquet")).expect("episode 2");
    assert_eq!(a, b, "collection is reproducible from its seed");

    // An existing dataset is never overwritten.
    let out = tether(&[
        "collect",
        "route",
        "--episodes",
        "1",
        "--out",
        data.to_str().expect("utf8"),
    ]);
    assert!(!out.status.success());
    assert!(text(&out).1.contains("already holds"), "{}", text(&out).1);

    let models = tmp.path().join("models");
    let out = python(&[
        "-m",
        "tether_train",
        "route",
        "--data",
        data.to_str().expect("utf8"),
        "--out",
        models.to_str().expect("utf8"),
        "--config",
        "tiny",
        "--steps",
        "2",
        "--threads",
        "1",
    ]);
    assert!(out.status.success(), "training failed: {}", text(&out).1);

    let eval = tmp.path().join("eval");
    let out = tether(&[
        "eval",
        "--single-clip",
        "--primitives",
        "route,route_scripted",
        "--trials",
        "1",
        "--seed",
        "3",
        "--models",
        models.to_str().expect("utf8"),
        "--out",
        eval.to_str().expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("route_scripted") && stdout.contains("overall"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(eval.join("single_clip.csv")).expect("single_clip.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("primitive,shape,successes,trials"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4, "{csv}");
    for r in &rows {
        assert_eq!(
            r[3], "5",
            "five clip positions x one trial per shape: {csv}"
        );
    }
    let record: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(eval.join("single_clip.json")).expect("single_clip.json"),
    )
    .expect("single_clip.json parses");
    assert_eq!(
        record["cord"], "laid",
        "the default protocol lays the cord anew"
    );
    // The learned primitive ran through the models (not an error on every trial).
    let trials = std::fs::read_to_string(eval.join("single_clip_trials.csv")).expect("trials");
    let route_rows: Vec<&str> = trials.lines().filter(|l| l.starts_with("route,")).collect();
    assert_eq!(route_rows.len(), 10);
    assert!(route_rows.iter().all(|l| !l.contains("error")), "{trials}");
}

/// Successes per primitive from `single_clip.csv`, both cord shapes together.
fn successes(csv: &str, primitive: &str) -> u32 {
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r.first() == Some(&primitive))
        .map(|r| {
            r.get(2)
                .and_then(|v| v.parse::<u32>().ok())
                .expect("successes column")
        })
        .sum()
}

/// Learned and scripted successes of the shipped models against the paper's scripted baseline
/// (configs/single_clip), the same 20 seeded trials: what a user gets from `models/route`
/// without training anything.
fn shipped_against_the_papers_scripted_strategy() -> (u32, u32, String) {
    let tmp = tempfile::tempdir().expect("temp");
    let out = tether(&[
        "eval",
        "--single-clip",
        "--primitives",
        "route,route_scripted",
        "--config",
        root()
            .join("configs/single_clip/paper_scripted.toml")
            .to_str()
            .expect("utf8"),
        "--models",
        root().join("models/route").to_str().expect("utf8"),
        "--trials",
        "2",
        "--seed",
        "0",
        "--out",
        tmp.path().to_str().expect("utf8"),
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let csv = std::fs::read_to_string(tmp.path().join("single_clip.csv")).expect("csv");
    (
        successes(&csv, "route"),
        successes(&csv, "route_scripted"),
        stdout,
    )
}

#[test]
fn the_shipped_route_model_routes_more_often_than_the_papers_scripted_strategy() {
    // Issue #4's target (learned at least twice the scripted successes), lost on the images of
    // issue #6 (session 8: 5/20 against 12/20) and back with the beta-NLL recipe (session 9:
    // 20/20 against 12/20; the layout model of session 19: 18/20). It also guards the whole learned pipeline (export, manifests,
    // encoder service, head, safety): a model that loads but does not steer routes few of these.
    let (learned, scripted, stdout) = shipped_against_the_papers_scripted_strategy();
    assert!(
        learned >= scripted + 5 && learned >= 15,
        "learned {learned}/20 vs scripted {scripted}/20:\n{stdout}"
    );
}

#[test]
fn a_missing_model_directory_is_named() {
    let tmp = tempfile::tempdir().expect("temp");
    let missing = tmp.path().join("no_models_here");
    let out = tether(&[
        "eval",
        "--single-clip",
        "--trials",
        "1",
        "--models",
        missing.to_str().expect("utf8"),
        "--out",
        tmp.path().join("e").to_str().expect("utf8"),
    ]);
    assert!(!out.status.success());
    let err = text(&out).1;
    assert!(
        err.contains("no_models_here") && err.contains("models directory"),
        "{err}"
    );
}
