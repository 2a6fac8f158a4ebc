//! The episode loop (DESIGN section 1): the selector decides, the chosen primitive is started
//! and ticked until it ends or hits its budget, and the bookkeeping moves through the clips.

use std::collections::HashMap;

use serde::Serialize;
use tether_skill_api::host::{PrimitiveHandle, SelectorHandle};
use tether_skill_api::{Decision, GripperCommand, SkillError, Status, TaskInfo};

use crossbeam_channel::Sender;

use crate::backend::Backend;
use crate::record::{Event, OperatorLink, Proposal, Verdict};
use crate::registry::Registry;
use crate::task::Task;

/// Optional companions of an episode: the recorder's channel and the operator's.
#[derive(Default)]
pub struct Hooks<'a> {
    /// Events go to the recorder here.
    pub record: Option<Sender<Event>>,
    /// Each decision is put to this operator, who may accept, override or stop it.
    pub operator: Option<&'a OperatorLink>,
}

/// Most primitives remembered per clip (the paper's history length).
pub const HISTORY_LEN: usize = 6;

/// The primitive that moves on to the next clip; it resets the history.
pub const GO_NEXT: &str = "go_next";

/// How one primitive ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PrimitiveRun {
    /// Its name.
    pub name: String,
    /// Clip it worked on.
    pub clip: usize,
    /// Ticks it took.
    pub ticks: u32,
    /// `succeeded`, `failed: why`, `tick_budget`, or `error: why`.
    pub outcome: String,
}

/// The record of one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Task name.
    pub task: String,
    /// Selector name.
    pub selector: String,
    /// Seed.
    pub seed: u64,
    /// Routed through every clip, as judged by the backend.
    pub success: bool,
    /// What went wrong, when it did (e.g. `go_next_unrouted`, `budget`, `plugin_error`).
    pub failure_class: Option<String>,
    /// Details of the failure.
    pub failure_detail: Option<String>,
    /// Per clip, routed at the end.
    pub routed: Vec<bool>,
    /// Every primitive run, in order.
    pub primitives: Vec<PrimitiveRun>,
    /// Simulated (or wall) seconds.
    pub duration: f64,
    /// TCP speed when the episode ended (m/s): zero after any stop.
    pub final_tcp_speed: f64,
    /// Fingerprint of the final backend state (bit-exact replays give the same).
    pub state_digest: Option<String>,
}

/// Why an episode could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The selector is not registered.
    #[error("no selector {0:?} is loaded; `tether plugins` lists what is")]
    UnknownSelector(String),
    /// The selector's constructor refused its configuration.
    #[error("selector {name:?} refused its configuration: {error}")]
    SelectorConfig {
        /// Selector name.
        name: String,
        /// Its error.
        error: SkillError,
    },
}

enum End {
    Finished,
    Failed(&'static str, String),
}

/// Runs one episode of `task` with the selector `selector_name` on `backend`.
pub fn run_episode(
    registry: &Registry,
    task: &Task,
    selector_name: &str,
    selector_config: &toml::Table,
    seed: u64,
    backend: &mut dyn Backend,
    hooks: &Hooks<'_>,
) -> Result<EpisodeResult, RunError> {
    let emit = |ev: Event| {
        if let Some(tx) = &hooks.record {
            // The recorder going away must never stop the arm's owner.
            let _ = tx.send(ev);
        }
    };
    let span = tracing::info_span!("episode", task = %task.name, selector = selector_name, seed);
    let _e = span.enter();
    let entry = registry
        .selectors
        .get(selector_name)
        .ok_or_else(|| RunError::UnknownSelector(selector_name.to_string()))?;
    let mut selector: SelectorHandle =
        entry
            .entry
            .create(&selector_config.to_string())
            .map_err(|error| RunError::SelectorConfig {
                name: selector_name.to_string(),
                error,
            })?;
    let clip_count = backend.clip_count();
    emit(Event::Start {
        task: task.name.clone(),
        selector: selector_name.to_string(),
        seed,
        clips: clip_count,
    });
    let info = TaskInfo {
        name: task.name.as_str().into(),
        clips: (0..clip_count)
            .filter_map(|i| backend.clip(i))
            .collect::<Vec<_>>()
            .into(),
    };

    let budgets = &task.file.budgets;
    let mut runs: Vec<PrimitiveRun> = Vec::new();
    let mut primitives: HashMap<String, PrimitiveHandle> = HashMap::new();
    let mut history: Vec<String> = Vec::new();
    let mut clip = 0usize;
    let mut per_clip = 0u32;
    let mut unrouted_go_next = None;
    backend.set_current_clip(0);

    let end = (|| -> End {
        if let Err(e) = selector.reset(&info) {
            return End::Failed("plugin_error", format!("selector reset: {e}"));
        }
        let mut clip_span = tracing::info_span!("clip", index = clip).entered();
        loop {
            if runs.len() as u32 >= budgets.primitives_per_episode {
                return End::Failed(
                    "budget",
                    format!("{} primitives in the episode", runs.len()),
                );
            }
            if per_clip >= budgets.primitives_per_clip {
                return End::Failed("budget", format!("{per_clip} primitives on clip {clip}"));
            }
            if let Err(e) = backend.refresh_perception() {
                return End::Failed("perception", e.to_string());
            }
            let z = backend.tcp_pose().position[2];
            let decision = match selector.decide(clip, clip_count, &history, z, &mut *backend) {
                Ok(d) => d,
                Err(e) => {
                    return End::Failed("plugin_error", format!("selector {selector_name}: {e}"))
                }
            };
            let proposed = match decision {
                Decision::Finish => return End::Finished,
                Decision::Act(twist, grip) => {
                    if let Err(e) = backend
                        .gripper(grip)
                        .and_then(|_| backend.send_twist(twist))
                    {
                        tracing::warn!(error = %e, "direct action refused");
                    }
                    per_clip += 1;
                    runs.push(PrimitiveRun {
                        name: "act".into(),
                        clip,
                        ticks: 1,
                        outcome: format!("{twist:?} {:?}", grip == GripperCommand::Close),
                    });
                    continue;
                }
                Decision::Run(name) => name,
            };
            let (name, by) = match hooks.operator {
                None => (proposed.clone(), "selector"),
                Some(op) => {
                    let p = Proposal {
                        clip,
                        history: history.clone(),
                        proposed: proposed.clone(),
                    };
                    match op
                        .proposals
                        .send(p)
                        .ok()
                        .and_then(|_| op.verdicts.recv().ok())
                    {
                        None | Some(Verdict::Accept) => (proposed.clone(), "selector"),
                        Some(Verdict::Override(n)) => (n, "operator"),
                        Some(Verdict::Stop) => {
                            return End::Failed(
                                "operator_stop",
                                "the operator stopped the episode".into(),
                            )
                        }
                    }
                }
            };
            emit(Event::Decision {
                clip,
                history: history.clone(),
                proposed,
                chosen: name.clone(),
                by,
            });
            if !registry.primitives.contains_key(&name) {
                return End::Failed(
                    "unknown_primitive",
                    format!("selector asked for {name:?}, which no loaded plugin provides"),
                );
            }
            if !primitives.contains_key(&name) {
                let config = task
                    .file
                    .primitives
                    .get(&name)
                    .map(|t| t.to_string())
                    .unwrap_or_default();
                match registry.primitives[&name].entry.create(&config) {
                    Ok(p) => {
                        primitives.insert(name.clone(), p);
                    }
                    Err(e) => {
                        return End::Failed(
                            "plugin_error",
                            format!("primitive {name} refused its configuration: {e}"),
                        )
                    }
                }
            }
            let prim = primitives.get_mut(&name).expect("inserted above");
            let _p = tracing::info_span!("primitive", name = %name).entered();
            let (ticks, outcome) = run_primitive(
                prim,
                &name,
                budgets.ticks_per_primitive,
                backend,
                hooks.record.as_ref(),
            );
            drop(_p);
            let ok = outcome == "succeeded";
            let error = outcome.starts_with("error");
            runs.push(PrimitiveRun {
                name: name.clone(),
                clip,
                ticks,
                outcome: outcome.clone(),
            });
            emit(Event::Primitive {
                name: name.clone(),
                clip,
                ticks,
                outcome: outcome.clone(),
            });
            selector.observe_outcome(&name, ok);
            if error {
                return End::Failed(
                    "plugin_error",
                    format!("{name}: {}", outcome.trim_start_matches("error: ")),
                );
            }
            per_clip += 1;
            history.push(name.clone());
            if history.len() > HISTORY_LEN {
                history.remove(0);
            }
            if name == GO_NEXT {
                if let Some(routed) = backend.judge() {
                    if !routed.get(clip).copied().unwrap_or(false) && unrouted_go_next.is_none() {
                        unrouted_go_next = Some(clip);
                    }
                }
                if clip + 1 >= clip_count {
                    return End::Finished;
                }
                clip += 1;
                per_clip = 0;
                history.clear();
                backend.set_current_clip(clip);
                drop(clip_span);
                clip_span = tracing::info_span!("clip", index = clip).entered();
            }
        }
    })();

    backend.stop_arm();
    let routed = backend.judge().unwrap_or_default();
    let success = !routed.is_empty() && routed.iter().all(|r| *r);
    let (failure_class, failure_detail) = match (&end, success) {
        (End::Failed(class, detail), _) => (Some(class.to_string()), Some(detail.clone())),
        (End::Finished, true) => (None, None),
        (End::Finished, false) => {
            // The first clip left unrouted says what went wrong: no cable in hand, or moving on.
            let first = routed.iter().position(|r| !r).unwrap_or(0);
            let on_first: Vec<&PrimitiveRun> = runs.iter().filter(|p| p.clip == first).collect();
            let picked = on_first
                .iter()
                .any(|p| p.name == "pickup" && p.outcome == "succeeded");
            let tried = on_first.iter().any(|p| p.name == "pickup");
            if tried && !picked {
                (
                    Some("pickup_missed".into()),
                    Some(format!("no pickup succeeded on clip {first}")),
                )
            } else if let Some(c) = unrouted_go_next {
                (
                    Some("go_next_unrouted".into()),
                    Some(format!("go_next while clip {c} was not routed")),
                )
            } else {
                (
                    Some("not_routed".into()),
                    Some(format!("routed {routed:?}")),
                )
            }
        }
    };
    let result = EpisodeResult {
        task: task.name.clone(),
        selector: selector_name.to_string(),
        seed,
        success,
        failure_class,
        failure_detail,
        routed,
        primitives: runs,
        duration: backend.elapsed(),
        final_tcp_speed: backend.tcp_speed(),
        state_digest: backend.state_digest(),
    };
    tracing::info!(success = result.success, failure = ?result.failure_class, "episode done");
    emit(Event::End {
        result: result.clone(),
    });
    Ok(result)
}

/// Starts and ticks one primitive; returns the ticks used and its outcome. Any error or panic
/// stops the arm at once.
pub fn run_primitive(
    prim: &mut PrimitiveHandle,
    name: &str,
    tick_budget: u32,
    backend: &mut dyn Backend,
    record: Option<&Sender<Event>>,
) -> (u32, String) {
    if let Err(e) = backend
        .refresh_perception()
        .and_then(|_| prim.start(&mut *backend))
    {
        backend.stop_arm();
        return (0, format!("error: start: {e}"));
    }
    for tick in 0..tick_budget {
        let _t = tracing::trace_span!("tick", n = tick).entered();
        let status = backend
            .refresh_perception()
            .and_then(|_| prim.tick(&mut *backend));
        if let Some(tx) = record {
            let p = backend.tcp_pose();
            let tcp = [p.position[0], p.position[1], p.position[2], p.yaw()];
            let _ = tx.send(Event::Tick {
                primitive: name.to_string(),
                tick,
                tcp,
            });
        }
        match status {
            Ok(Status::Running) => continue,
            Ok(Status::Succeeded) => return (tick + 1, "succeeded".into()),
            Ok(Status::Failed(why)) => return (tick + 1, format!("failed: {why}")),
            Err(e) => {
                backend.stop_arm();
                tracing::error!(primitive = name, error = %e, "primitive error; arm stopped");
                return (tick + 1, format!("error: {e}"));
            }
        }
    }
    prim.abort(&mut *backend);
    backend.stop_arm();
    (tick_budget, "tick_budget".into())
}
