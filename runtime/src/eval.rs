//! `tether eval`: seeded trials of several tasks and selectors, with a success table and
//! CSV/JSON records.

use std::path::Path;

use serde::Serialize;

use crate::backends::BackendError;
use crate::outcome::EpisodeResult;
use crate::perception::Perception;
use crate::registry::Registry;
use crate::scheduler::{run_episode, RunError};
use crate::task::Task;

/// One trial, as written to `trials.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrialRow {
    /// Task name.
    pub task: String,
    /// Selector name.
    pub selector: String,
    /// Episode seed.
    pub seed: u64,
    /// Routed through every clip.
    pub success: bool,
    /// What went wrong (a `FailureClass` in snake_case), or empty.
    pub failure_class: String,
    /// The clip at which it failed, or empty.
    pub failed_clip: Option<usize>,
    /// The plugin a `plugin_error` or `plugin_timeout` names, or empty.
    pub failed_plugin: String,
    /// Per clip, routed at the end: `1` or `0`, space-separated.
    pub routed: String,
    /// The primitives run, space-separated.
    pub primitives: String,
    /// Fingerprint of the final state (bit-exact replays give the same), or empty.
    pub state_digest: String,
    /// Number of clips (stages) of the task.
    pub clips: usize,
    /// The clip each primitive worked on, space-separated (aligned with `primitives`).
    pub primitive_clips: String,
    /// Per primitive, whether its own outcome was success (`1` or `0`), space-separated
    /// (aligned with `primitives`).
    pub succeeded: String,
    /// Per primitive, whether its clip was routed when it ended (`1`, `0`, or `-` without a
    /// judge), space-separated (aligned with `primitives`).
    pub achieved: String,
}

/// How often a primitive left its clip routed, per selector, primitive, the primitive before
/// it on the same clip and clip index, as written to `primitives.csv`: where the primitives
/// bound an episode (a route right after a pickup against a route retried, clip 0 against
/// the later ones).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PrimitiveRow {
    /// Selector name.
    pub selector: String,
    /// The primitive.
    pub primitive: String,
    /// The primitive run before it on the same clip (`start` for the clip's first).
    pub after: String,
    /// The clip index.
    pub clip: usize,
    /// Runs.
    pub runs: u32,
    /// Runs whose own outcome was success.
    pub succeeded: u32,
    /// Runs that ended with the clip routed (as the backend judges).
    pub achieved: u32,
}

/// Successes per task and selector, as written to `summary.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SummaryRow {
    /// Task name.
    pub task: String,
    /// Selector name.
    pub selector: String,
    /// Successful trials.
    pub successes: u32,
    /// Trials run.
    pub trials: u32,
}

/// Successes per clip count and selector over every task with that many clips, with how the
/// failures ended, as written to `by_clips.csv` (the paper's tables are by clip count).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClipsRow {
    /// Number of clips.
    pub clips: usize,
    /// Selector name.
    pub selector: String,
    /// Successful trials.
    pub successes: u32,
    /// Trials run.
    pub trials: u32,
    /// Tasks pooled.
    pub tasks: u32,
    /// Failures by class (`class count`, `; `-separated, most frequent first).
    pub failures: String,
    /// Failures by the clip at which they failed (`clip count`, `; `-separated).
    pub failed_at: String,
}

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An episode could not start.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A task's scene could not be built.
    #[error(transparent)]
    Task(#[from] crate::task::TaskError),
    /// The backend could not be opened.
    #[error(transparent)]
    Backend(#[from] BackendError),
    /// Models could not be loaded.
    #[error(transparent)]
    Models(#[from] tether_inference::InferenceError),
    /// The operator ended the evaluation before a trial.
    #[error("the operator ended the evaluation")]
    Stopped,
    /// Writing the records failed.
    #[error("writing {}: {reason}", path.display())]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
}

/// An in-process operator evaluated as if it were a selector (e.g. a simulated expert that
/// reads the truth): its trials run the task's own selector and put every proposal to a fresh
/// operator from `make`; its rows carry `name`.
#[derive(Clone, Copy)]
pub struct Operator<'a> {
    /// The name `--selectors` uses and the rows carry.
    pub name: &'a str,
    /// A fresh operator for one trial.
    pub make: &'a (dyn Fn() -> Box<dyn crate::scheduler::Oracle> + Sync),
}

/// What every trial of an evaluation runs with.
#[derive(Clone, Copy, Default)]
pub struct Setup<'a> {
    /// Operators that may be named in place of a selector.
    pub operators: &'a [Operator<'a>],
    /// Models (ONNX + manifests), if any.
    pub perception: Option<&'a Perception>,
    /// The backend by name; each task's `[backend]` when `None`.
    pub backend: Option<&'a str>,
    /// The task's failure classifier.
    pub classify: Option<crate::scheduler::Classifier>,
    /// The operator at the other end of the channel: on a backend that cannot judge (a real
    /// arm) they lay out the cell before each trial and judge each clip after it.
    pub operator: Option<&'a crate::record::OperatorLink>,
}

/// Runs one episode of `task` with `selector` from `seed`.
pub fn run_trial(
    registry: &Registry,
    task: &Task,
    selector: &str,
    seed: u64,
    setup: Setup<'_>,
) -> Result<EpisodeResult, EvalError> {
    let mut ctx = crate::backends::context(task, seed, setup.backend)?;
    ctx = ctx.with_perception(setup.perception);
    if ctx.judge().is_none() {
        if let Some(op) = setup.operator {
            if !op.ready(&task.name, selector, seed) {
                // As Ctrl-C: the evaluation ends after the trials that ran.
                crate::estop::request();
                return Err(EvalError::Stopped);
            }
        }
    }
    let operator = setup.operators.iter().find(|o| o.name == selector);
    let mut oracle = operator.map(|o| (o.make)());
    let own = &task.file.selector.name;
    let name = if operator.is_some() { own } else { selector };
    let config = task.selector_config(name);
    let mut result = run_episode(
        registry,
        task,
        name,
        &config,
        seed,
        &mut ctx,
        &mut crate::scheduler::Hooks {
            classify: setup.classify,
            operator: setup.operator,
            oracle: oracle
                .as_mut()
                .map(|b| &mut **b as &mut dyn crate::scheduler::Oracle),
            ..Default::default()
        },
    )?;
    if let Some(o) = operator {
        result.selector = o.name.to_string();
    }
    Ok(result)
}

/// Runs `trials` seeded trials (seeds `seed`, `seed + 1`, ...: the same for every selector, so
/// that they meet the same cords) of every task with every selector; `on_trial` is called after
/// each. After the operator's stop (Ctrl-C, or a trial they would not start) it returns the
/// trials that ran to their end.
pub fn evaluate(
    registry: &Registry,
    tasks: &[Task],
    selectors: &[String],
    trials: u32,
    seed: u64,
    setup: Setup<'_>,
    mut on_trial: impl FnMut(&TrialRow),
) -> Result<Vec<TrialRow>, EvalError> {
    let mut rows = Vec::new();
    for task in tasks {
        for selector in selectors {
            for k in 0..trials {
                let r = match run_trial(registry, task, selector, seed + k as u64, setup) {
                    Err(EvalError::Stopped) => return Ok(rows),
                    r => r?,
                };
                // The operator's stop (Ctrl-C) cut this trial short: it is not counted.
                if crate::estop::requested()
                    && r.failure_class == Some(crate::outcome::FailureClass::OperatorStop)
                {
                    return Ok(rows);
                }
                let row = TrialRow {
                    task: r.task.clone(),
                    selector: r.selector.clone(),
                    seed: r.seed,
                    success: r.success,
                    failure_class: r.failure_class.map(|c| c.to_string()).unwrap_or_default(),
                    failed_clip: r.failed_clip,
                    failed_plugin: r.failed_plugin.clone().unwrap_or_default(),
                    routed: r
                        .routed
                        .iter()
                        .map(|&b| if b { "1" } else { "0" })
                        .collect::<Vec<_>>()
                        .join(" "),
                    state_digest: r.state_digest.clone().unwrap_or_default(),
                    primitives: r
                        .primitives
                        .iter()
                        .map(|p| p.name.as_str())
                        .collect::<Vec<_>>()
                        .join(" "),
                    clips: r.routed.len(),
                    primitive_clips: r
                        .primitives
                        .iter()
                        .map(|p| p.clip.to_string())
                        .collect::<Vec<_>>()
                        .join(" "),
                    succeeded: r
                        .primitives
                        .iter()
                        .map(|p| if p.outcome.succeeded() { "1" } else { "0" })
                        .collect::<Vec<_>>()
                        .join(" "),
                    achieved: r
                        .primitives
                        .iter()
                        .map(|p| match p.achieved {
                            Some(true) => "1",
                            Some(false) => "0",
                            None => "-",
                        })
                        .collect::<Vec<_>>()
                        .join(" "),
                };
                on_trial(&row);
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// Successes per (task, selector), in first-seen order.
pub fn summarise(rows: &[TrialRow]) -> Vec<SummaryRow> {
    let mut out: Vec<SummaryRow> = Vec::new();
    for r in rows {
        match out
            .iter_mut()
            .find(|s| s.task == r.task && s.selector == r.selector)
        {
            Some(s) => {
                s.trials += 1;
                s.successes += r.success as u32;
            }
            None => out.push(SummaryRow {
                task: r.task.clone(),
                selector: r.selector.clone(),
                successes: r.success as u32,
                trials: 1,
            }),
        }
    }
    out
}

/// The distinct values of `items` in the order they first appear.
fn first_seen<'a>(items: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for it in items {
        if !out.contains(&it) {
            out.push(it);
        }
    }
    out
}

/// Successes per (clip count, selector), in order of clip count then first-seen selector.
pub fn summarise_by_clips(rows: &[TrialRow]) -> Vec<ClipsRow> {
    use std::collections::BTreeMap;
    let selectors = first_seen(rows.iter().map(|r| r.selector.as_str()));
    let mut counts: Vec<usize> = rows.iter().map(|r| r.clips).collect();
    counts.sort_unstable();
    counts.dedup();
    let joined = |m: BTreeMap<String, u32>, by_count: bool| {
        let mut v: Vec<(String, u32)> = m.into_iter().collect();
        if by_count {
            v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        }
        v.iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect::<Vec<_>>()
            .join("; ")
    };
    let mut out = Vec::new();
    for &clips in &counts {
        for sel in &selectors {
            let of: Vec<&TrialRow> = rows
                .iter()
                .filter(|r| r.clips == clips && r.selector == *sel)
                .collect();
            if of.is_empty() {
                continue;
            }
            let mut tasks: Vec<&str> = of.iter().map(|r| r.task.as_str()).collect();
            tasks.sort_unstable();
            tasks.dedup();
            let mut classes: BTreeMap<String, u32> = BTreeMap::new();
            let mut at: BTreeMap<String, u32> = BTreeMap::new();
            for r in of.iter().filter(|r| !r.success) {
                *classes.entry(r.failure_class.clone()).or_default() += 1;
                if let Some(c) = r.failed_clip {
                    *at.entry(format!("clip {c}")).or_default() += 1;
                }
            }
            out.push(ClipsRow {
                clips,
                selector: sel.to_string(),
                successes: of.iter().filter(|r| r.success).count() as u32,
                trials: of.len() as u32,
                tasks: tasks.len() as u32,
                failures: joined(classes, true),
                failed_at: joined(at, false),
            });
        }
    }
    out
}

/// Primitive runs per (selector, primitive, primitive before on the clip, clip), in order of
/// first-seen selector, then primitive, then `after`, then clip; rows without a judge count
/// no achievement.
pub fn summarise_primitives(rows: &[TrialRow]) -> Vec<PrimitiveRow> {
    let mut out: Vec<PrimitiveRow> = Vec::new();
    for r in rows {
        let names: Vec<&str> = r.primitives.split_whitespace().collect();
        let clips: Vec<usize> = r
            .primitive_clips
            .split_whitespace()
            .filter_map(|c| c.parse().ok())
            .collect();
        let achieved: Vec<&str> = r.achieved.split_whitespace().collect();
        let succeeded: Vec<&str> = r.succeeded.split_whitespace().collect();
        if clips.len() != names.len() {
            continue;
        }
        for (i, (name, &clip)) in names.iter().zip(&clips).enumerate() {
            let after = match i.checked_sub(1) {
                Some(j) if clips[j] == clip => names[j],
                _ => "start",
            };
            let row = match out.iter_mut().find(|p| {
                p.selector == r.selector
                    && p.primitive == *name
                    && p.after == after
                    && p.clip == clip
            }) {
                Some(p) => p,
                None => {
                    out.push(PrimitiveRow {
                        selector: r.selector.clone(),
                        primitive: name.to_string(),
                        after: after.to_string(),
                        clip,
                        runs: 0,
                        succeeded: 0,
                        achieved: 0,
                    });
                    out.last_mut().expect("just pushed")
                }
            };
            row.runs += 1;
            row.succeeded += u32::from(succeeded.get(i) == Some(&"1"));
            row.achieved += u32::from(achieved.get(i) == Some(&"1"));
        }
    }
    let selectors: Vec<String> = first_seen(rows.iter().map(|r| r.selector.as_str()))
        .into_iter()
        .map(String::from)
        .collect();
    let rank = |s: &str| selectors.iter().position(|x| x == s).unwrap_or(usize::MAX);
    out.sort_by(|a, b| {
        (rank(&a.selector), &a.primitive, &a.after, a.clip).cmp(&(
            rank(&b.selector),
            &b.primitive,
            &b.after,
            b.clip,
        ))
    });
    out
}

/// The per-primitive table as text: one row per selector, primitive and `after`, one column
/// per clip (`achieved/runs`).
pub fn table_primitives(rows: &[PrimitiveRow]) -> String {
    let mut clips: Vec<usize> = rows.iter().map(|r| r.clip).collect();
    clips.sort_unstable();
    clips.dedup();
    let mut out = format!("{:<16} {:<12} {:<14}", "selector", "primitive", "after");
    for c in &clips {
        out += &format!(" {:>9}", format!("clip {c}"));
    }
    out.push('\n');
    let mut keys: Vec<(&str, &str, &str)> = Vec::new();
    for r in rows {
        let k = (r.selector.as_str(), r.primitive.as_str(), r.after.as_str());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (sel, prim, after) in keys {
        out += &format!("{sel:<16} {prim:<12} {after:<14}");
        for c in &clips {
            match rows.iter().find(|r| {
                r.selector == sel && r.primitive == prim && r.after == after && r.clip == *c
            }) {
                Some(r) => out += &format!(" {:>9}", format!("{}/{}", r.achieved, r.runs)),
                None => out += &format!(" {:>9}", "-"),
            }
        }
        out.push('\n');
    }
    out
}

/// The by-clip-count table as text: one row per clip count, one column per selector.
pub fn table_by_clips(rows: &[ClipsRow]) -> String {
    let selectors = first_seen(rows.iter().map(|r| r.selector.as_str()));
    let mut out = format!("{:<20}", "clips");
    for s in &selectors {
        out += &format!(" {s:>16}");
    }
    out.push('\n');
    let mut counts: Vec<usize> = rows.iter().map(|r| r.clips).collect();
    counts.dedup();
    for c in counts {
        out += &format!("{:<20}", c);
        for s in &selectors {
            match rows.iter().find(|r| r.clips == c && r.selector == *s) {
                Some(r) => out += &format!(" {:>16}", format!("{}/{}", r.successes, r.trials)),
                None => out += &format!(" {:>16}", "-"),
            }
        }
        out.push('\n');
    }
    out
}

/// The success table as text: one row per task, one column per selector.
pub fn table(summary: &[SummaryRow]) -> String {
    let selectors = first_seen(summary.iter().map(|s| s.selector.as_str()));
    let tasks = first_seen(summary.iter().map(|s| s.task.as_str()));
    let mut out = format!("{:<20}", "task");
    for s in &selectors {
        out += &format!(" {s:>16}");
    }
    out.push('\n');
    let mut totals = vec![(0u32, 0u32); selectors.len()];
    for t in &tasks {
        out += &format!("{t:<20}");
        for (i, s) in selectors.iter().enumerate() {
            let cell = summary.iter().find(|r| r.task == *t && r.selector == *s);
            match cell {
                Some(r) => {
                    totals[i].0 += r.successes;
                    totals[i].1 += r.trials;
                    out += &format!(" {:>16}", format!("{}/{}", r.successes, r.trials));
                }
                None => out += &format!(" {:>16}", "-"),
            }
        }
        out.push('\n');
    }
    if tasks.len() > 1 {
        out += &format!("{:<20}", "total");
        for (s, n) in totals {
            out += &format!(" {:>16}", format!("{s}/{n}"));
        }
        out.push('\n');
    }
    out
}

/// Writes `summary.csv`, `by_clips.csv`, `primitives.csv`, `trials.csv` and their JSON twins
/// into `dir`.
pub fn write_records(dir: &Path, rows: &[TrialRow]) -> Result<(), EvalError> {
    let err = |path: &Path, e: &dyn std::fmt::Display| EvalError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| err(dir, &e))?;
    let summary = summarise(rows);
    fn csv_file<T: Serialize>(path: &Path, items: &[T]) -> Result<(), String> {
        let mut w = csv::Writer::from_path(path).map_err(|e| e.to_string())?;
        for it in items {
            w.serialize(it).map_err(|e| e.to_string())?;
        }
        w.flush().map_err(|e| e.to_string())
    }
    let p = dir.join("summary.csv");
    csv_file(&p, &summary).map_err(|e| err(&p, &e))?;
    let p = dir.join("trials.csv");
    csv_file(&p, rows).map_err(|e| err(&p, &e))?;
    let by_clips = summarise_by_clips(rows);
    let p = dir.join("by_clips.csv");
    csv_file(&p, &by_clips).map_err(|e| err(&p, &e))?;
    let primitives = summarise_primitives(rows);
    let p = dir.join("primitives.csv");
    csv_file(&p, &primitives).map_err(|e| err(&p, &e))?;
    for (name, value) in [
        ("summary.json", serde_json::to_value(&summary)),
        ("by_clips.json", serde_json::to_value(&by_clips)),
        ("primitives.json", serde_json::to_value(&primitives)),
        ("trials.json", serde_json::to_value(rows)),
    ] {
        let p = dir.join(name);
        let v = value.map_err(|e| err(&p, &e))?;
        let text = serde_json::to_string_pretty(&v).map_err(|e| err(&p, &e))?;
        std::fs::write(&p, text).map_err(|e| err(&p, &e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(task: &str, selector: &str, clips: usize, fail: Option<(&str, usize)>) -> TrialRow {
        TrialRow {
            task: task.into(),
            selector: selector.into(),
            seed: 0,
            success: fail.is_none(),
            failure_class: fail.map(|f| f.0.to_string()).unwrap_or_default(),
            failed_clip: fail.map(|f| f.1),
            failed_plugin: String::new(),
            routed: String::new(),
            primitives: String::new(),
            state_digest: String::new(),
            clips,
            primitive_clips: String::new(),
            succeeded: String::new(),
            achieved: String::new(),
        }
    }

    #[test]
    fn counts_how_often_each_primitive_left_its_clip_routed() {
        let mut a = row("two", "expert", 2, None);
        a.primitives = "pickup route route pickup route go_next pickup route go_next".into();
        a.primitive_clips = "0 0 0 0 0 0 1 1 1".into();
        a.achieved = "0 0 0 0 1 1 0 1 1".into();
        a.succeeded = "1 1 0 1 1 1 1 1 1".into();
        let mut b = row("two", "expert", 2, Some(("budget", 1)));
        b.primitives = "pickup route go_next pickup route".into();
        b.primitive_clips = "0 0 0 1 1".into();
        b.achieved = "0 1 1 0 0".into();
        b.succeeded = "1 1 1 1 1".into();
        let p = summarise_primitives(&[a, b]);
        let get = |prim: &str, after: &str, clip: usize| {
            p.iter()
                .find(|r| r.primitive == prim && r.after == after && r.clip == clip)
                .map(|r| (r.achieved, r.runs))
        };
        assert_eq!(get("route", "pickup", 0), Some((2, 3)));
        assert_eq!(get("route", "route", 0), Some((0, 1)));
        let claimed = p
            .iter()
            .find(|r| r.primitive == "route" && r.after == "pickup" && r.clip == 1)
            .map(|r| r.succeeded);
        assert_eq!(
            claimed,
            Some(2),
            "a route that claimed success with the cord out counts"
        );
        assert_eq!(get("route", "pickup", 1), Some((1, 2)));
        assert_eq!(get("pickup", "start", 1), Some((0, 2)));
        assert_eq!(get("pickup", "route", 0), Some((0, 1)));
        let t = table_primitives(&p);
        let line = t
            .lines()
            .find(|l| {
                l.split_whitespace()
                    .take(3)
                    .eq(["expert", "route", "pickup"])
            })
            .expect("a route-after-pickup row");
        assert!(line.contains("2/3") && line.contains("1/2"), "{t}");
    }

    #[test]
    fn pools_tasks_by_clip_count_with_their_failures() {
        let rows = vec![
            row("three_a", "learned", 3, None),
            row("three_b", "learned", 3, Some(("go_next_unrouted", 1))),
            row("three_b", "learned", 3, Some(("go_next_unrouted", 2))),
            row("three_a", "state_machine", 3, Some(("pickup_missed", 0))),
            row("one_a", "learned", 1, None),
        ];
        let by = summarise_by_clips(&rows);
        assert_eq!(by.len(), 3);
        assert_eq!((by[0].clips, by[0].selector.as_str()), (1, "learned"));
        let l3 = &by[1];
        assert_eq!((l3.clips, l3.successes, l3.trials, l3.tasks), (3, 1, 3, 2));
        assert_eq!(l3.failures, "go_next_unrouted 2");
        assert_eq!(l3.failed_at, "clip 1 1; clip 2 1");
        assert_eq!(by[2].failures, "pickup_missed 1");
        let t = table_by_clips(&by);
        assert!(
            t.lines()
                .nth(2)
                .is_some_and(|l| l.contains("1/3") && l.contains("0/1")),
            "{t}"
        );
    }
}
