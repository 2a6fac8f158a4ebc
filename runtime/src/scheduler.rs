//! The episode loop (DESIGN section 1): the selector decides, the chosen primitive is started
//! and ticked at the control period until it ends or hits its budget, and the bookkeeping
//! moves through the stages. The scheduler owns the clock: every tick takes at least one
//! control period on the backend's clock, and every plugin call runs under the watchdog.
//!
//! The scheduler names no primitive: which primitives advance the stage is the task's
//! `[stages] advance_on`, and what a failure means for the task is its classifier's
//! (`Hooks::classify`; the cable-routing one is `tether_cable::verdict::classify`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tether_skill_api::host::{PrimitiveHandle, SelectorHandle};
use tether_skill_api::{Decision, ErrorKind, SkillError, Status, TaskInfo};

use crossbeam_channel::Sender;

use crate::context::HostContext;
use crate::outcome::{EpisodeResult, FailureClass, Outcome, PrimitiveRun};
use crate::record::{Event, OperatorLink, Proposal, Verdict};
use crate::registry::Registry;
use crate::task::Task;
use crate::watchdog::{lock, CallError, Shared, Worker};

/// Says what a finished episode with some stage not achieved means for its task: given the
/// per-stage verdict at the end, the runs, and per stage whether it was achieved when the
/// episode moved on from it, the class, a detail, and the stage it names.
pub type Classifier =
    fn(&[bool], &[PrimitiveRun], &[Option<bool>]) -> (FailureClass, String, usize);

/// The task-agnostic classification: the first stage not achieved.
pub fn not_achieved(
    routed: &[bool],
    _: &[PrimitiveRun],
    _: &[Option<bool>],
) -> (FailureClass, String, usize) {
    let first = routed.iter().position(|r| !r).unwrap_or(0);
    (FailureClass::NotRouted, format!("routed {routed:?}"), first)
}

/// An operator inside the host's process who sees the host context when it answers: a
/// simulated expert reading the simulator's truth through it, or a recorder that captures the
/// moment of each decision. It answers every proposal, in place of the operator channel.
pub trait Oracle {
    /// The verdict on `proposal`.
    fn decide(&mut self, ctx: &mut HostContext, proposal: &Proposal) -> Verdict;
}

/// Optional companions of an episode: the recorder's channel, the operator (at the end of a
/// channel, or in-process with the context in hand), and the task's failure classifier.
#[derive(Default)]
pub struct Hooks<'a> {
    /// Events go to the recorder here.
    pub record: Option<Sender<Event>>,
    /// Each decision is put to this operator, who may accept, override or stop it.
    pub operator: Option<&'a OperatorLink>,
    /// Each decision is put to this in-process operator instead (it takes precedence).
    pub oracle: Option<&'a mut dyn Oracle>,
    /// What a failed episode means for the task (`not_achieved` when `None`).
    pub classify: Option<Classifier>,
}

/// Most primitives remembered per clip (the paper's history length).
pub const HISTORY_LEN: usize = 6;

/// Why an episode could not run at all (nothing has moved).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The selector is not registered.
    #[error("no selector {0:?} is loaded; `tether plugins` lists what is")]
    UnknownSelector(String),
    /// A plugin refused its configuration table: the message names the task file, the line
    /// and column of the key where it is written, the plugin and what is wrong.
    #[error("{message}")]
    Config {
        /// The plugin.
        name: String,
        /// `file:line:column: ...`.
        message: String,
    },
    /// The plugin thread could not be started, or a constructor hung.
    #[error("plugin {name:?}: {reason}")]
    Plugin {
        /// The plugin.
        name: String,
        /// What happened.
        reason: String,
    },
}

/// How an episode loop ended.
enum End {
    Finished,
    Failed {
        class: FailureClass,
        detail: String,
        plugin: Option<String>,
    },
}

impl End {
    fn failed(class: FailureClass, detail: impl Into<String>) -> Self {
        End::Failed {
            class,
            detail: detail.into(),
            plugin: None,
        }
    }
    fn plugin(class: FailureClass, plugin: &str, detail: impl Into<String>) -> Self {
        End::Failed {
            class,
            detail: detail.into(),
            plugin: Some(plugin.to_string()),
        }
    }
    /// The end for a fault the backend has latched, if any; `during` names the primitive it
    /// stopped.
    fn on_fault(ctx: &HostContext, during: Option<&str>) -> Option<Self> {
        let fault = ctx.fault()?;
        let during = during.map_or(String::new(), |name| format!(" during {name}"));
        Some(End::failed(
            FailureClass::HardwareFault,
            format!(
                "the {} backend stopped the arm{during}: {fault}",
                ctx.backend().name()
            ),
        ))
    }
}

/// The plugin calls of one episode: the worker thread and the deadline of each call.
pub struct Calls {
    worker: Worker,
    deadline: Duration,
}

impl Calls {
    /// A worker thread for one episode; each call may take `deadline` of its own time.
    pub fn start(deadline: Duration) -> std::io::Result<Self> {
        Ok(Self {
            worker: Worker::start()?,
            deadline,
        })
    }

    /// Runs `job` on the worker under the deadline.
    pub fn call<R: Send + 'static>(
        &mut self,
        ctx: &mut HostContext,
        job: impl FnOnce(&mut dyn tether_skill_api::host::HostHardware) -> R + Send + 'static,
    ) -> Result<R, CallError> {
        self.worker.call(ctx, self.deadline, job)
    }

    /// Runs a job that needs no hardware (constructors, `reset`, `observe_outcome`).
    fn call_plain<R: Send + 'static>(
        &mut self,
        ctx: &mut HostContext,
        job: impl FnOnce() -> R + Send + 'static,
    ) -> Result<R, CallError> {
        self.worker.call(ctx, self.deadline, move |_| job())
    }
}

/// `file:line:column: ...` for a plugin's configuration error, at the key it names inside
/// `table` (e.g. `primitives.pickup`), or at the table.
fn config_error(task: &Task, table: &str, kind: &str, name: &str, error: &SkillError) -> String {
    let mut keys = vec![table];
    if let Some(k) = &error.key {
        keys.push(k);
    }
    // The glue of `export_plugin!` starts the message with the plugin's name.
    let message = if error.message.starts_with(name) {
        error.message.clone()
    } else {
        format!("{kind} {name}: {}", error.message)
    };
    task.error_at(&keys, &message)
}

/// Builds the selector and every primitive `task` configures, as an episode would before the
/// arm moves, and checks that the primitives the stages advance on are loaded: every problem,
/// each naming the task file, line and column.
pub fn check_plugins(
    registry: &Registry,
    task: &Task,
    selector_name: &str,
    selector_config: &toml::Table,
) -> Vec<String> {
    let mut problems = Vec::new();
    let mut ctx = HostContext::new(Box::new(crate::backends::NullBackend::default()), task, 0);
    let mut calls = match Calls::start(deadline_of(task)) {
        Ok(c) => c,
        Err(e) => return vec![format!("cannot start the plugin thread: {e}")],
    };
    // The selector to run, then every other one the task configures (`[selectors.NAME]`).
    let mut selectors = vec![(
        selector_name.to_string(),
        selector_config.clone(),
        task.selector_config_key(selector_name),
        "selector.name".to_string(),
    )];
    for (name, table) in &task.file.selectors {
        if name != selector_name {
            let key = format!("selectors.{name}");
            selectors.push((name.clone(), table.clone(), key.clone(), key));
        }
    }
    for (name, table, key, name_key) in selectors {
        match registry.selectors.get(&name) {
            None => problems.push(task.error_at(
                &[&name_key],
                &format!("no selector {name:?} is loaded; `tether plugins` lists what is"),
            )),
            Some(s) => {
                let entry = s.entry;
                let text = table.to_string();
                match calls.call(&mut ctx, move |_| entry.create(&text).map(|_| ())) {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => problems.push(config_error(task, &key, "selector", &name, &e)),
                    Err(e) => problems.push(format!("selector {name:?}: constructor {e}")),
                }
            }
        }
    }
    for name in task.file.primitives.keys() {
        if !registry.primitives.contains_key(name) {
            problems.push(task.error_at(
                &[&format!("primitives.{name}")],
                &format!("[primitives.{name}]: no loaded plugin provides {name:?}; `tether plugins` lists what is"),
            ));
            continue;
        }
        if calls.worker.abandoned() {
            break;
        }
        if let Err(e) = create_primitive(registry, task, name, &mut calls, &mut ctx) {
            problems.push(e.to_string());
        }
    }
    for (i, name) in task.advance_on().iter().enumerate() {
        if !registry.primitives.contains_key(name) {
            problems.push(task.error_at(
                &[&format!("stages.advance_on[{i}]")],
                &format!("stages.advance_on names {name:?}, which no loaded plugin provides"),
            ));
        }
    }
    problems
}

/// Checks the loaded models against the loaded plugins: every primitive a selector head's
/// vocabulary names must be provided by a plugin (the head would choose it).
pub fn check_models(
    registry: &Registry,
    perception: &crate::perception::Perception,
) -> Vec<String> {
    let mut problems = Vec::new();
    for head in perception.store().heads() {
        let Some(sel) = head.manifest.selector.as_ref() else {
            continue;
        };
        for name in &sel.vocabulary {
            if !registry.primitives.contains_key(name) {
                problems.push(format!(
                    "{}: model {:?}: [selector] vocabulary names the primitive {name:?}, which no loaded \
                     plugin provides; `tether plugins` lists what is (add its plugin directory with \
                     --plugin-dir, or use a head trained on these primitives)",
                    head.manifest_path.display(),
                    head.name()
                ));
            }
        }
    }
    problems
}

/// The watchdog deadline of a task's plugin calls.
pub fn deadline_of(task: &Task) -> Duration {
    Duration::from_secs_f64(task.file.watchdog.deadline)
}

/// Creates the primitive `name` from its table in `task` on the worker (for drivers that run
/// primitives outside an episode, with [`run_primitive`]).
pub fn create_primitive(
    registry: &Registry,
    task: &Task,
    name: &str,
    calls: &mut Calls,
    ctx: &mut HostContext,
) -> Result<Shared<PrimitiveHandle>, RunError> {
    let entry = registry
        .primitives
        .get(name)
        .ok_or_else(|| RunError::Plugin {
            name: name.to_string(),
            reason: "no loaded plugin provides it; `tether plugins` lists them".into(),
        })?
        .entry;
    let config = task
        .file
        .primitives
        .get(name)
        .map(|t| t.to_string())
        .unwrap_or_default();
    match calls.call_plain(ctx, move || entry.create(&config)) {
        Ok(Ok(p)) => Ok(Arc::new(Mutex::new(p))),
        Ok(Err(error)) => Err(RunError::Config {
            name: name.to_string(),
            message: config_error(
                task,
                &format!("primitives.{name}"),
                "primitive",
                name,
                &error,
            ),
        }),
        Err(e) => Err(RunError::Plugin {
            name: name.to_string(),
            reason: format!("constructor {e}"),
        }),
    }
}

/// Runs one episode of `task` with the selector `selector_name` on the host context `ctx`.
pub fn run_episode(
    registry: &Registry,
    task: &Task,
    selector_name: &str,
    selector_config: &toml::Table,
    seed: u64,
    ctx: &mut HostContext,
    hooks: &mut Hooks<'_>,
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
        .ok_or_else(|| RunError::UnknownSelector(selector_name.to_string()))?
        .entry;
    let mut calls = Calls::start(deadline_of(task)).map_err(|e| RunError::Plugin {
        name: selector_name.to_string(),
        reason: format!("cannot start the plugin thread: {e}"),
    })?;
    let config_text = selector_config.to_string();
    let selector: Shared<SelectorHandle> =
        match calls.call_plain(ctx, move || entry.create(&config_text)) {
            Ok(Ok(s)) => Arc::new(Mutex::new(s)),
            Ok(Err(error)) => {
                return Err(RunError::Config {
                    name: selector_name.to_string(),
                    message: config_error(
                        task,
                        &task.selector_config_key(selector_name),
                        "selector",
                        selector_name,
                        &error,
                    ),
                })
            }
            Err(e) => {
                return Err(RunError::Plugin {
                    name: selector_name.to_string(),
                    reason: format!("constructor {e}"),
                })
            }
        };
    // Every primitive the task configures is built before anything moves, so that a bad
    // table fails here and not mid-episode.
    let mut primitives: HashMap<String, Shared<PrimitiveHandle>> = HashMap::new();
    for name in task.file.primitives.keys() {
        if registry.primitives.contains_key(name) {
            let p = create_primitive(registry, task, name, &mut calls, ctx)?;
            primitives.insert(name.clone(), p);
        }
    }
    let clip_count = tether_skill_api::host::HostHardware::clip_count(ctx);
    emit(Event::Start {
        task: task.name.clone(),
        selector: selector_name.to_string(),
        seed,
        clips: clip_count,
    });
    let info = TaskInfo {
        name: task.name.as_str().into(),
        clips: (0..clip_count)
            .filter_map(|i| tether_skill_api::host::HostHardware::clip(ctx, i))
            .collect(),
    };

    let budgets = task.file.budgets.clone();
    let advance_on = task.advance_on();
    let start_time = ctx.now();
    let mut runs: Vec<PrimitiveRun> = Vec::new();
    let mut history: Vec<String> = Vec::new();
    let mut clip = 0usize;
    let mut per_clip = 0u32;
    let mut primitive_runs = 0u32;
    let mut actions = 0u32;
    let mut at_advance: Vec<Option<bool>> = vec![None; clip_count];
    // How each primitive of `history` ended.
    let mut outcomes: Vec<Outcome> = Vec::new();
    ctx.set_current_clip(0);

    let end = (|| -> End {
        let sel = selector.clone();
        match calls.call_plain(ctx, move || lock(&sel).reset(&info)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return End::plugin(
                    FailureClass::PluginError,
                    selector_name,
                    format!("selector reset: {e}"),
                )
            }
            Err(e) => {
                return End::plugin(
                    FailureClass::PluginTimeout,
                    selector_name,
                    format!("selector {selector_name} reset {e}"),
                )
            }
        }
        let mut clip_span = tracing::info_span!("clip", index = clip).entered();
        loop {
            if crate::estop::requested() {
                return End::failed(
                    FailureClass::OperatorStop,
                    "the operator's emergency stop (Ctrl-C)",
                );
            }
            if let Some(end) = End::on_fault(ctx, None) {
                return end;
            }
            if primitive_runs >= budgets.primitives_per_episode {
                return End::failed(
                    FailureClass::Budget,
                    format!("{primitive_runs} primitives in the episode"),
                );
            }
            if per_clip >= budgets.primitives_per_clip {
                return End::failed(
                    FailureClass::Budget,
                    format!("{per_clip} primitives on clip {clip}"),
                );
            }
            let tick_start = ctx.now();
            if let Err(e) = ctx.refresh_perception() {
                return End::failed(FailureClass::Perception, e.to_string());
            }
            let z = tether_skill_api::host::HostHardware::tcp_pose(ctx).position[2];
            let sel = selector.clone();
            let hist = history.clone();
            let decision = match calls.call(ctx, move |hw| {
                lock(&sel).decide(clip, clip_count, &hist, z, hw)
            }) {
                Ok(Ok(d)) => d,
                Ok(Err(e)) => {
                    return End::plugin(
                        FailureClass::PluginError,
                        selector_name,
                        format!("selector {selector_name}: {e}"),
                    )
                }
                Err(e) => {
                    return End::plugin(
                        FailureClass::PluginTimeout,
                        selector_name,
                        format!("selector {selector_name} decide {e}"),
                    )
                }
            };
            let proposed = match decision {
                Decision::Finish => return End::Finished,
                Decision::Act(twist, grip) => {
                    if actions >= budgets.actions_per_episode {
                        return End::failed(
                            FailureClass::Budget,
                            format!("{actions} direct actions in the episode"),
                        );
                    }
                    actions += 1;
                    // A direct action holds for one control period, as a primitive's tick.
                    let refusals = ctx.refusals();
                    let r = ctx.act(twist, grip);
                    ctx.wait_until(tick_start + ctx.control_period());
                    let r = r.and_then(|_| ctx.check_inside());
                    let outcome = match r {
                        Ok(()) => Outcome::Succeeded,
                        Err(e) if ctx.refusals() > refusals => Outcome::Refused {
                            reason: e.message.to_string(),
                        },
                        Err(e) => Outcome::Error {
                            message: e.to_string(),
                        },
                    };
                    runs.push(PrimitiveRun {
                        name: "act".into(),
                        clip,
                        ticks: 1,
                        outcome: outcome.clone(),
                        achieved: ctx.judge().and_then(|r| r.get(clip).copied()),
                    });
                    if let Outcome::Error { message } = outcome {
                        return End::plugin(FailureClass::PluginError, selector_name, message);
                    }
                    continue;
                }
                Decision::Run(name) => name,
            };
            let proposal = Proposal {
                clip,
                history: history.clone(),
                outcomes: outcomes.clone(),
                proposed: proposed.clone(),
            };
            let verdict = match (hooks.oracle.as_deref_mut(), hooks.operator) {
                (Some(oracle), _) => Some(oracle.decide(ctx, &proposal)),
                (None, Some(op)) => op.decide(proposal),
                (None, None) => None,
            };
            let (name, by) = match verdict {
                None | Some(Verdict::Accept) => (proposed.clone(), "selector"),
                Some(Verdict::Override(n)) => (n, "operator"),
                Some(Verdict::Stop) => {
                    return End::failed(
                        FailureClass::OperatorStop,
                        "the operator stopped the episode",
                    )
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
                return End::failed(
                    FailureClass::UnknownPrimitive,
                    format!("selector asked for {name:?}, which no loaded plugin provides"),
                );
            }
            if !primitives.contains_key(&name) {
                match create_primitive(registry, task, &name, &mut calls, ctx) {
                    Ok(p) => {
                        primitives.insert(name.clone(), p);
                    }
                    Err(e) => return End::plugin(FailureClass::PluginError, &name, e.to_string()),
                }
            }
            let prim = primitives[&name].clone();
            let _p = tracing::info_span!("primitive", name = %name).entered();
            let (ticks, outcome) = run_primitive(
                &prim,
                &name,
                budgets.ticks_per_primitive,
                ctx,
                &mut calls,
                hooks.record.as_ref(),
            );
            drop(_p);
            runs.push(PrimitiveRun {
                name: name.clone(),
                clip,
                ticks,
                outcome: outcome.clone(),
                achieved: ctx.judge().and_then(|r| r.get(clip).copied()),
            });
            emit(Event::Primitive {
                name: name.clone(),
                clip,
                ticks,
                outcome: outcome.clone(),
            });
            // A hardware fault is the cause of whatever the primitive then reported.
            if let Some(end) = End::on_fault(ctx, Some(&name)) {
                return end;
            }
            match &outcome {
                Outcome::Error { message } => {
                    return End::plugin(
                        FailureClass::PluginError,
                        &name,
                        format!("{name}: {message}"),
                    )
                }
                Outcome::Timeout { message } => {
                    return End::plugin(
                        FailureClass::PluginTimeout,
                        &name,
                        format!("{name}: {message}"),
                    )
                }
                _ => {}
            }
            let sel = selector.clone();
            let (n, ok) = (name.clone(), outcome.clone());
            if let Err(e) =
                calls.call_plain(ctx, move || lock(&sel).observe_outcome(&n, &ending_of(&ok)))
            {
                return End::plugin(
                    FailureClass::PluginTimeout,
                    selector_name,
                    format!("selector {selector_name} observe_outcome {e}"),
                );
            }
            per_clip += 1;
            primitive_runs += 1;
            history.push(name.clone());
            outcomes.push(outcome.clone());
            if history.len() > HISTORY_LEN {
                history.remove(0);
                outcomes.remove(0);
            }
            if advance_on.contains(&name) {
                if let (Some(routed), Some(slot)) = (ctx.judge(), at_advance.get_mut(clip)) {
                    *slot = Some(routed.get(clip).copied().unwrap_or(false));
                }
                if clip + 1 >= clip_count {
                    return End::Finished;
                }
                clip += 1;
                per_clip = 0;
                history.clear();
                outcomes.clear();
                ctx.set_current_clip(clip);
                drop(clip_span);
                clip_span = tracing::info_span!("clip", index = clip).entered();
            }
        }
    })();

    ctx.stop_arm();
    // Without a simulator's truth the operator judges, once the arm has stopped.
    let judgement = match ctx.judge() {
        Some(r) => Some((r, "backend")),
        None => hooks
            .operator
            .and_then(|op| op.judge(clip_count))
            .map(|r| (r, "operator")),
    };
    if let Some((routed, by)) = &judgement {
        emit(Event::Judged {
            routed: routed.clone(),
            by,
        });
    }
    let judged = judgement.is_some();
    let (routed, judged_by) =
        judgement.map_or((Vec::new(), None), |(r, by)| (r, Some(by.to_string())));
    let success = !routed.is_empty() && routed.iter().all(|r| *r);
    let (failure_class, failure_detail, failed_plugin, failed_clip) = match end {
        End::Failed {
            class,
            detail,
            plugin,
        } => (Some(class), Some(detail), plugin, Some(clip)),
        End::Finished if success => (None, None, None, None),
        End::Finished if !judged => (
            Some(FailureClass::Unjudged),
            Some(format!(
                "the {} backend cannot judge the stages and no operator did (`tether run` asks at the end of an episode)",
                ctx.backend().name()
            )),
            None,
            None,
        ),
        End::Finished => {
            let classify = hooks.classify.unwrap_or(not_achieved);
            let (class, detail, at) = classify(&routed, &runs, &at_advance);
            (Some(class), Some(detail), None, Some(at))
        }
    };
    let result = EpisodeResult {
        task: task.name.clone(),
        selector: selector_name.to_string(),
        backend: ctx.backend().name().to_string(),
        seed,
        success,
        failure_class,
        failure_detail,
        failed_clip,
        failed_plugin,
        routed,
        judged_by,
        primitives: runs,
        duration: ctx.now() - start_time,
        final_tcp_speed: ctx.tcp_speed(),
        safety_events: ctx.safety_events.clone(),
        state_digest: ctx.state_digest(),
    };
    tracing::info!(success = result.success, failure = ?result.failure_class, "episode done");
    emit(Event::End {
        result: result.clone(),
    });
    Ok(result)
}

/// Starts and ticks one primitive until it ends, the budget runs out or `until` says so;
/// returns the ticks used and its outcome.
fn run_ticks(
    prim: &Shared<PrimitiveHandle>,
    name: &str,
    tick_budget: u32,
    ctx: &mut HostContext,
    calls: &mut Calls,
    record: Option<&Sender<Event>>,
    until: &mut dyn FnMut(&HostContext) -> bool,
) -> (u32, Outcome) {
    let refusals = ctx.refusals();
    let refused = |ctx: &HostContext, e: &SkillError| {
        (e.kind == ErrorKind::Hardware && ctx.refusals() > refusals).then(|| Outcome::Refused {
            reason: e.message.to_string(),
        })
    };
    let timeout = |e: CallError| Outcome::Timeout {
        message: e.to_string(),
    };
    if let Err(e) = ctx.refresh_perception() {
        ctx.stop_arm();
        return (
            0,
            Outcome::Error {
                message: format!("perception: {e}"),
            },
        );
    }
    let p = prim.clone();
    match calls.call(ctx, move |hw| lock(&p).start(hw)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            ctx.stop_arm();
            return (
                0,
                refused(ctx, &e).unwrap_or(Outcome::Error {
                    message: format!("start: {e}"),
                }),
            );
        }
        Err(e) => return (0, timeout(e)),
    }
    let mut used = tick_budget;
    for tick in 0..tick_budget {
        let _t = tracing::trace_span!("tick", n = tick).entered();
        let deadline = ctx.now() + ctx.control_period();
        let status = match ctx.refresh_perception() {
            Ok(()) => {
                let p = prim.clone();
                match calls.call(ctx, move |hw| lock(&p).tick(hw)) {
                    Ok(s) => s,
                    Err(e) => return (tick + 1, timeout(e)),
                }
            }
            Err(e) => Err(SkillError::hardware(format!("perception: {e}"))),
        };
        // The tick holds for the rest of its control period (a tick that moved the arm for
        // longer has already used it up).
        ctx.wait_until(deadline);
        let status = status.and_then(|s| ctx.check_inside().map(|_| s));
        if let Some(tx) = record {
            let p = tether_skill_api::host::HostHardware::tcp_pose(ctx);
            let tcp = [p.position[0], p.position[1], p.position[2], p.yaw()];
            let _ = tx.send(Event::Tick {
                primitive: name.to_string(),
                tick,
                tcp,
            });
        }
        let ticks = tick + 1;
        match status {
            Ok(Status::Running) if until(ctx) => {
                used = ticks;
                break;
            }
            Ok(Status::Running) => continue,
            Ok(_) if ctx.refusals() > refusals => {
                // A command was refused during the run: whatever the plugin says, it did not
                // do what it set out to.
                ctx.stop_arm();
                let reason = ctx
                    .safety_events
                    .last()
                    .cloned()
                    .unwrap_or_else(|| "a command was refused".into());
                return (ticks, Outcome::Refused { reason });
            }
            Ok(Status::Succeeded) => return (ticks, Outcome::Succeeded),
            Ok(Status::Failed(reason)) => return (ticks, Outcome::Failed { reason }),
            Err(e) => {
                ctx.stop_arm();
                if let Some(o) = refused(ctx, &e) {
                    tracing::warn!(primitive = name, error = %e, "command refused; primitive failed, arm stopped");
                    return (ticks, o);
                }
                tracing::error!(primitive = name, error = %e, "primitive error; arm stopped");
                return (
                    ticks,
                    Outcome::Error {
                        message: e.to_string(),
                    },
                );
            }
        }
    }
    ctx.stop_arm();
    (used, Outcome::TickBudget)
}

/// How a run ended, as plugins hear it (`None` for a timeout: the plugin is not called again).
pub fn ending_of(outcome: &Outcome) -> tether_skill_api::Ending {
    use tether_skill_api::Ending;
    match outcome {
        Outcome::Succeeded => Ending::Succeeded,
        Outcome::Failed { reason } => Ending::Failed(reason.clone()),
        Outcome::TickBudget => Ending::TickBudget,
        Outcome::Refused { reason } => Ending::Refused(reason.clone()),
        Outcome::Error { message } | Outcome::Timeout { message } => Ending::Error(message.clone()),
    }
}

/// Starts and ticks one primitive at the control period, then calls its `stop` with how it
/// ended (except after a timeout); returns the ticks used and the outcome. Any error,
/// refusal, panic or timeout stops the arm at once.
pub fn run_primitive(
    prim: &Shared<PrimitiveHandle>,
    name: &str,
    tick_budget: u32,
    ctx: &mut HostContext,
    calls: &mut Calls,
    record: Option<&Sender<Event>>,
) -> (u32, Outcome) {
    run_primitive_until(prim, name, tick_budget, ctx, calls, record, &mut |_| false)
}

/// [`run_primitive`], ended early as if its tick budget had run out after the first tick at
/// which `until` holds for the context (a running primitive only): a teacher taking over from
/// a learned primitive at a state of its choosing.
pub fn run_primitive_until(
    prim: &Shared<PrimitiveHandle>,
    name: &str,
    tick_budget: u32,
    ctx: &mut HostContext,
    calls: &mut Calls,
    record: Option<&Sender<Event>>,
    until: &mut dyn FnMut(&HostContext) -> bool,
) -> (u32, Outcome) {
    let (ticks, outcome) = run_ticks(prim, name, tick_budget, ctx, calls, record, until);
    if matches!(outcome, Outcome::Timeout { .. }) {
        return (ticks, outcome);
    }
    let p = prim.clone();
    let ending = ending_of(&outcome);
    match calls.call(ctx, move |hw| lock(&p).stop(hw, &ending)) {
        Ok(()) => (ticks, outcome),
        Err(e) => (
            ticks,
            Outcome::Timeout {
                message: format!("stop {e}"),
            },
        ),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    use tether_skill_api::host::PrimitiveHandle;
    use tether_skill_api::{
        CameraCalibration, GripperCommand, Hardware, Image, Pose, Primitive, SkillError, Status,
        Twist4,
    };

    use super::*;
    use crate::backend::Backend;
    use crate::backends::NullBackend;

    /// The null backend, noting when it was told to stop (wall clock).
    struct Watched {
        inner: NullBackend,
        stopped: Arc<Mutex<Option<Instant>>>,
    }

    impl Backend for Watched {
        fn name(&self) -> &str {
            "watched"
        }
        fn tcp_pose(&self) -> Pose {
            self.inner.tcp_pose()
        }
        fn tcp_speed(&self) -> f64 {
            self.inner.tcp_speed()
        }
        fn command_twist(&mut self, l: [f64; 3], w: f64) -> Result<(), SkillError> {
            self.inner.command_twist(l, w)
        }
        fn start_move(&mut self, p: Pose) -> Result<(), SkillError> {
            self.inner.start_move(p)
        }
        fn command_gripper(&mut self, c: GripperCommand) -> Result<(), SkillError> {
            self.inner.command_gripper(c)
        }
        fn motion_done(&self) -> bool {
            self.inner.motion_done()
        }
        fn holding(&self) -> bool {
            false
        }
        fn cameras(&self) -> Vec<String> {
            self.inner.cameras()
        }
        fn capture(&mut self, c: &str) -> Result<Image, SkillError> {
            self.inner.capture(c)
        }
        fn calibration(&self, c: &str) -> Result<CameraCalibration, SkillError> {
            self.inner.calibration(c)
        }
        fn stop(&mut self) {
            let mut s = self.stopped.lock().unwrap_or_else(|e| e.into_inner());
            s.get_or_insert_with(Instant::now);
            self.inner.stop();
        }
        fn now(&self) -> f64 {
            self.inner.now()
        }
        fn wait_until(&mut self, t: f64) {
            self.inner.wait_until(t)
        }
    }

    /// Moves on its first tick, then never returns.
    struct Hang(u32);

    impl Primitive for Hang {
        const NAME: &'static str = "hang";
        const DESCRIPTION: &'static str = "moves, then never returns";
        type Config = ();
        fn new(_: ()) -> Result<Self, SkillError> {
            Ok(Hang(0))
        }
        fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
            self.0 += 1;
            if self.0 == 1 {
                hw.send_twist(Twist4 {
                    vx: 0.05,
                    ..Twist4::default()
                })?;
                return Ok(Status::Running);
            }
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
    }

    /// Sends a twist and says it succeeded, whatever the host answered.
    struct IgnoresRefusal;

    impl Primitive for IgnoresRefusal {
        const NAME: &'static str = "ignores";
        const DESCRIPTION: &'static str = "claims success after a refused command";
        type Config = ();
        fn new(_: ()) -> Result<Self, SkillError> {
            Ok(IgnoresRefusal)
        }
        fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
            let _ = hw.send_twist(Twist4 {
                vx: f64::NAN,
                ..Twist4::default()
            });
            Ok(Status::Succeeded)
        }
    }

    /// Moves to a target outside the workspace box and passes the refusal on with `?`, as
    /// the scripted primitives do.
    struct MovesOutside;

    impl Primitive for MovesOutside {
        const NAME: &'static str = "outside";
        const DESCRIPTION: &'static str = "moves to a target outside the box";
        type Config = ();
        fn new(_: ()) -> Result<Self, SkillError> {
            Ok(MovesOutside)
        }
        fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
            hw.move_to(Pose::from_xyz_yaw(0.0, 0.0, 2.0, 0.0))?;
            Ok(Status::Succeeded)
        }
    }

    fn task() -> Task {
        crate::testing::point_task(1, "none")
    }

    #[test]
    fn a_refused_move_fails_the_primitive_not_the_episode() {
        let mut ctx = HostContext::new(Box::new(NullBackend::default()), &task(), 0);
        let mut calls = Calls::start(Duration::from_secs(1)).expect("worker");
        let prim = Arc::new(Mutex::new(PrimitiveHandle::in_process(MovesOutside)));
        let (_, outcome) = run_primitive(&prim, "outside", 10, &mut ctx, &mut calls, None);
        assert!(
            matches!(&outcome, Outcome::Refused { reason } if reason.contains("outside the workspace")),
            "{outcome:?}"
        );
        assert!(!outcome.ends_episode());
    }

    #[test]
    fn a_hung_tick_is_stopped_within_one_control_period_of_its_deadline() {
        let stopped = Arc::new(Mutex::new(None));
        let backend = Watched {
            inner: NullBackend::default(),
            stopped: stopped.clone(),
        };
        let mut ctx = HostContext::new(Box::new(backend), &task(), 0);
        let deadline = Duration::from_millis(300);
        let mut calls = Calls::start(deadline).expect("worker");
        let prim = Arc::new(Mutex::new(PrimitiveHandle::in_process(Hang(0))));
        let started = Instant::now();
        let (ticks, outcome) = run_primitive(&prim, "hang", 10, &mut ctx, &mut calls, None);
        assert_eq!(ticks, 2);
        assert!(matches!(outcome, Outcome::Timeout { .. }), "{outcome:?}");
        let at = stopped
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .expect("the arm was stopped");
        let late = at.duration_since(started).saturating_sub(deadline);
        assert!(
            late < Duration::from_secs_f64(CONTROL_PERIOD_S),
            "stopped {late:?} after the deadline"
        );
        assert_eq!(ctx.tcp_speed(), 0.0);
        assert!(calls.worker.abandoned());
        let p = prim.clone();
        assert!(
            matches!(
                calls.call(&mut ctx, move |hw| lock(&p).tick(hw)),
                Err(CallError::Gone(_))
            ),
            "a given-up worker takes no more calls"
        );
    }

    #[test]
    fn a_primitive_whose_command_was_refused_cannot_succeed() {
        let mut ctx = HostContext::new(Box::new(NullBackend::default()), &task(), 0);
        let mut calls = Calls::start(Duration::from_secs(1)).expect("worker");
        let prim = Arc::new(Mutex::new(PrimitiveHandle::in_process(IgnoresRefusal)));
        let (_, outcome) = run_primitive(&prim, "ignores", 10, &mut ctx, &mut calls, None);
        assert!(matches!(outcome, Outcome::Refused { .. }), "{outcome:?}");
    }

    /// Runs forever, doing nothing.
    struct Idle;
    impl Primitive for Idle {
        const NAME: &'static str = "idle";
        const DESCRIPTION: &'static str = "runs forever, doing nothing";
        type Config = ();
        fn new(_: ()) -> Result<Self, SkillError> {
            Ok(Idle)
        }
        fn tick(&mut self, _: &mut Hardware<'_>) -> Result<Status, SkillError> {
            Ok(Status::Running)
        }
    }

    #[test]
    fn a_run_ended_by_its_caller_counts_the_ticks_it_ran() {
        let mut ctx = HostContext::new(Box::new(NullBackend::default()), &task(), 0);
        let mut calls = Calls::start(Duration::from_secs(1)).expect("worker");
        let prim = Arc::new(Mutex::new(PrimitiveHandle::in_process(Idle)));
        let t0 = ctx.now();
        let mut asked = 0;
        let mut until = |c: &HostContext| {
            asked += 1;
            c.now() - t0 > 6.5 * CONTROL_PERIOD_S
        };
        let (ticks, outcome) =
            run_primitive_until(&prim, "idle", 20, &mut ctx, &mut calls, None, &mut until);
        assert_eq!((ticks, outcome), (7, Outcome::TickBudget));
        assert_eq!(asked, 7, "asked once per running tick");
    }

    #[test]
    fn ticks_hold_for_the_control_period() {
        let mut ctx = HostContext::new(Box::new(NullBackend::default()), &task(), 0);
        let mut calls = Calls::start(Duration::from_secs(1)).expect("worker");
        let prim = Arc::new(Mutex::new(PrimitiveHandle::in_process(Idle)));
        let t0 = ctx.now();
        let (ticks, outcome) = run_primitive(&prim, "idle", 20, &mut ctx, &mut calls, None);
        assert_eq!((ticks, outcome), (20, Outcome::TickBudget));
        let took = ctx.now() - t0;
        assert!(
            (took - 20.0 * CONTROL_PERIOD_S).abs() < 0.01,
            "20 ticks took {took} s"
        );
    }

    const CONTROL_PERIOD_S: f64 = crate::context::CONTROL_PERIOD;
}

#[cfg(test)]
mod generic {
    /// The scheduler names no primitive of the repository's plugins: what a primitive means
    /// for a task is the task's (`[stages] advance_on`) or `verdict.rs`'s.
    #[test]
    fn the_scheduler_names_no_primitive() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut names = Vec::new();
        for group in ["skills", "selectors"] {
            for e in std::fs::read_dir(root.join(group)).expect("plugin dirs") {
                let src = e.expect("entry").path().join("src/lib.rs");
                let text = std::fs::read_to_string(&src).unwrap_or_default();
                for l in text.lines() {
                    if let Some(rest) = l.trim().strip_prefix("const NAME: &'static str = \"") {
                        names.push(rest.trim_end_matches("\";").to_string());
                    }
                }
            }
        }
        assert!(names.len() >= 6, "found {names:?}");
        let text = std::fs::read_to_string(root.join("runtime/src/scheduler.rs")).expect("source");
        let code = text.split("#[cfg(test)]").next().unwrap_or("");
        for n in &names {
            assert!(
                !code.contains(&format!("\"{n}\"")),
                "scheduler.rs names the primitive {n:?}"
            );
        }
    }
}
