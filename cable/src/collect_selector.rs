//! `tether collect selector`: high-level demonstrations. The simulated expert (`expert.rs`)
//! triggers one primitive at a time (the real plugins, the learned route among them) on
//! layouts drawn from the paper's distribution, through the same scheduler as every episode;
//! a [`Tap`] around the simulator records the whole episode at 5 Hz. Two datasets come out
//! of each successful episode (LeRobot v3 layout, atomic per episode):
//!
//! - `DIR/selector`: one row per decision (the three cameras the paper's selector sees, the
//!   TCP, the history of at most six primitive tokens of the current clip, right-aligned with
//!   0 as padding, and how each of them ended, the clip index and count, the label), each
//!   preceded by the 3-5 frames just before it, relabelled with the same label and flagged
//!   (the paper's relabelling);
//! - `DIR/flat`: every 5 Hz step of the episode, blocking moves included: images, TCP pose,
//!   gripper, and the gripper-frame twist plus gripper command that take it to the next step
//!   (for the flat baselines).
//!
//! Episodes that do not end with every clip routed are dropped and counted by failure class;
//! with `keep_failed` their decisions are written to `DIR/selector` too, flagged
//! `tether/success = false` (the flat dataset keeps routed episodes only). The expert decided
//! each of them seeing the truth, and dropping them drops most of the decisions after a route
//! that said "in" with the cord not in (docs/experiments.md, session 43).

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use tether_dataset::{DatasetWriter, EpisodeSummary, Feature, FeatureKind, Value};
use tether_runtime::context::HostContext;
use tether_runtime::outcome::EpisodeResult;
use tether_runtime::perception::Perception;
use tether_runtime::record::{Proposal, Verdict};
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{ending_of, run_episode, Hooks, Oracle};
use tether_runtime::tap::{Tap, TapFrame, TapLog};
use tether_runtime::task::{Task, TaskError};
use tether_skill_api::{outcome_tokens, Ending, GripperCommand, Image};

use crate::attempts::in_order;
use crate::collect::CollectError;
pub use crate::collect::Output;
use crate::expert::{Expert, Patience, Roles};

/// The cameras recorded (the paper's selector sees these three).
pub const CAMERAS: [&str; 3] = ["wrist45", "wrist225", "side"];

/// The recording rate (Hz): the paper's control rate.
pub const FPS: u32 = 5;

/// Primitive tokens a decision row carries (the paper's history length).
pub const HISTORY: usize = tether_runtime::scheduler::HISTORY_LEN;

/// Frames before each decision relabelled with its label (the paper: 3-5).
pub const RELABEL: std::ops::RangeInclusive<usize> = 3..=5;

/// What a collection run did.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct SelectorReport {
    /// Episodes written (to both datasets).
    pub episodes: usize,
    /// Episodes attempted.
    pub attempts: usize,
    /// Dropped episodes by failure class.
    pub dropped: BTreeMap<String, usize>,
    /// Written episodes by number of clips.
    pub by_clips: BTreeMap<usize, usize>,
    /// Decision rows written (relabelled ones included).
    pub decision_rows: usize,
    /// Decisions written per label (those of kept failed episodes included).
    pub labels: BTreeMap<String, usize>,
    /// 5 Hz steps written to the flat dataset.
    pub flat_steps: usize,
    /// Dropped episodes whose decisions were written to the selector dataset all the same
    /// (`keep_failed`), and their decision rows (in `decision_rows` too).
    #[serde(default)]
    pub kept_failed: usize,
}

/// One decision as the recorder saw it.
#[derive(Clone, Debug)]
pub struct DecisionRecord {
    /// The frame at the moment of the decision.
    pub frame: TapFrame,
    /// The grid frames just before it (oldest first), relabelled with its label.
    pub before: Vec<TapFrame>,
    /// The clip.
    pub clip: usize,
    /// The history of the clip at the decision, oldest first.
    pub history: Vec<String>,
    /// How each primitive of `history` ended.
    pub outcomes: Vec<Ending>,
    /// What ran.
    pub chosen: String,
}

/// An oracle that lets the expert decide and records each decision with the frames that led
/// to it, draining the tap as it goes.
pub struct Recorder {
    expert: Expert,
    log: TapLog,
    rng: ChaCha8Rng,
    /// Every grid frame so far, oldest first.
    pub frames: Vec<TapFrame>,
    /// Every decision so far.
    pub decisions: Vec<DecisionRecord>,
    /// The first frame that could not be taken.
    pub error: Option<String>,
}

impl Recorder {
    /// A recorder around `expert`, reading the tap through `log`; `seed` draws how many
    /// frames each decision relabels.
    pub fn new(expert: Expert, log: TapLog, seed: u64) -> Self {
        Self {
            expert,
            log,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5e1ec7),
            frames: Vec::new(),
            decisions: Vec::new(),
            error: None,
        }
    }

    /// Moves the tap's frames since the last call into `frames`.
    pub fn drain(&mut self) -> usize {
        let new = self.log.drain();
        let n = new.len();
        self.frames.extend(new);
        n
    }
}

impl Oracle for Recorder {
    fn decide(&mut self, ctx: &mut HostContext, p: &Proposal) -> Verdict {
        let verdict = self.expert.decide(ctx, p);
        let chosen = match &verdict {
            Verdict::Override(n) => n.clone(),
            Verdict::Accept => p.proposed.clone(),
            Verdict::Stop => return verdict,
        };
        let new = self.drain();
        let k = self.rng.gen_range(RELABEL).min(new);
        let before = self.frames[self.frames.len() - k..].to_vec();
        match ctx.backend_as_mut::<Tap>().map(Tap::snapshot) {
            Some(Ok(frame)) => self.decisions.push(DecisionRecord {
                frame,
                before,
                clip: p.clip,
                history: p.history.clone(),
                outcomes: p.outcomes.iter().map(ending_of).collect(),
                chosen,
            }),
            Some(Err(e)) => {
                self.error.get_or_insert_with(|| e.to_string());
            }
            None => {
                self.error
                    .get_or_insert_with(|| "the backend is not tapped".into());
            }
        }
        verdict
    }
}

fn vector(names: &[&str]) -> FeatureKind {
    FeatureKind::Vector(names.iter().map(|s| s.to_string()).collect())
}

fn image_features(size: (u32, u32)) -> Vec<Feature> {
    CAMERAS
        .iter()
        .map(|c| {
            Feature::new(
                &format!("observation.images.{c}"),
                FeatureKind::Image {
                    height: size.1,
                    width: size.0,
                },
            )
        })
        .collect()
}

/// The decision dataset's columns.
pub fn selector_features(size: (u32, u32)) -> Vec<Feature> {
    let mut f = image_features(size);
    let history: Vec<String> = (0..HISTORY).map(|i| format!("h{i}")).collect();
    f.extend([
        Feature::new("observation.state", vector(&["x", "y", "z", "yaw"])),
        Feature::new("observation.z", FeatureKind::Float),
        Feature::new("observation.holding", FeatureKind::Bool),
        Feature::new("observation.history", FeatureKind::Vector(history.clone())),
        Feature::new("observation.history_outcome", FeatureKind::Vector(history)),
        Feature::new("observation.clip_index", FeatureKind::Int),
        Feature::new("observation.clip_count", FeatureKind::Int),
        Feature::new("action", FeatureKind::Int),
        Feature::new("relabelled", FeatureKind::Bool),
        Feature::new("decision", FeatureKind::Int),
        Feature::new("next.done", FeatureKind::Bool),
    ]);
    f
}

/// The flat dataset's columns.
pub fn flat_features(size: (u32, u32)) -> Vec<Feature> {
    let mut f = image_features(size);
    f.extend([
        Feature::new("observation.state", vector(&["x", "y", "z", "yaw"])),
        Feature::new("observation.gripper", FeatureKind::Float),
        Feature::new("observation.holding", FeatureKind::Bool),
        Feature::new("observation.clip_index", FeatureKind::Int),
        Feature::new("primitive", FeatureKind::Int),
        Feature::new("action", vector(&["vx", "vy", "vz", "wz", "gripper"])),
        Feature::new("next.done", FeatureKind::Bool),
    ]);
    f
}

fn images(frame: &TapFrame) -> impl Iterator<Item = Value> + '_ {
    frame.images.iter().map(|im: &Image| Value::Rgb {
        width: im.width,
        height: im.height,
        data: im.data.clone(),
    })
}

fn state(frame: &TapFrame) -> Value {
    let p = frame.tcp.position;
    Value::Vector(vec![
        p[0] as f32,
        p[1] as f32,
        p[2] as f32,
        frame.tcp.yaw() as f32,
    ])
}

fn gripper(g: GripperCommand) -> f32 {
    match g {
        GripperCommand::Open => 0.0,
        GripperCommand::Close => 1.0,
    }
}

/// The history as tokens, right-aligned: the last primitive is always in the last slot.
pub fn history_tokens(roles: &Roles, history: &[String]) -> Vec<f32> {
    let recent = &history[history.len().saturating_sub(HISTORY)..];
    let mut t = vec![0.0; HISTORY - recent.len()];
    t.extend(recent.iter().map(|n| roles.token(n) as f32));
    t
}

/// The decision rows of one episode.
pub fn selector_rows(roles: &Roles, clips: usize, decisions: &[DecisionRecord]) -> Vec<Vec<Value>> {
    let mut rows = Vec::new();
    for (i, d) in decisions.iter().enumerate() {
        let label = roles.token(&d.chosen) - 1;
        let history = Value::Vector(history_tokens(roles, &d.history));
        let outcomes = Value::Vector(outcome_tokens(&d.outcomes, HISTORY));
        for (frame, relabelled) in d
            .before
            .iter()
            .map(|f| (f, true))
            .chain(std::iter::once((&d.frame, false)))
        {
            let mut row: Vec<Value> = images(frame).collect();
            row.extend([
                state(frame),
                Value::Float(frame.tcp.position[2] as f32),
                Value::Bool(frame.holding),
                history.clone(),
                outcomes.clone(),
                Value::Int(d.clip as i64),
                Value::Int(clips as i64),
                Value::Int(label),
                Value::Bool(relabelled),
                Value::Int(i as i64),
                Value::Bool(false),
            ]);
            rows.push(row);
        }
    }
    if let Some(Value::Bool(done)) = rows.last_mut().and_then(|r| r.last_mut()) {
        *done = true;
    }
    rows
}

/// The 5 Hz rows of one episode: each step's action is the gripper-frame twist that takes the
/// TCP to the next step's pose over one period, and the gripper command in force there.
pub fn flat_rows(
    roles: &Roles,
    frames: &[TapFrame],
    decisions: &[DecisionRecord],
) -> Vec<Vec<Value>> {
    let period = 1.0 / FPS as f64;
    let mut rows = Vec::with_capacity(frames.len());
    for (k, f) in frames.iter().enumerate() {
        // What was running: the last decision taken at or before this frame.
        let running = decisions
            .iter()
            .take_while(|d| d.frame.time <= f.time + 1e-9)
            .last();
        let next = frames.get(k + 1);
        let action = match next {
            Some(n) => {
                // Over the nominal period, not the measured gap between the frames (which a
                // simulator's substep or a robot's clock jitter a little): replayed at the
                // control rate, each action holds for one period.
                let dt = period;
                let (a, b) = (f.tcp.position, n.tcp.position);
                let linear = [(b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt];
                let dyaw = (n.tcp.yaw() - f.tcp.yaw() + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                let g = tether_runtime::safety::base_to_gripper(
                    &f.tcp.to_isometry(),
                    linear,
                    dyaw / dt,
                );
                vec![
                    g[0] as f32,
                    g[1] as f32,
                    g[2] as f32,
                    g[3] as f32,
                    gripper(n.gripper),
                ]
            }
            None => vec![0.0, 0.0, 0.0, 0.0, gripper(f.gripper)],
        };
        let mut row: Vec<Value> = images(f).collect();
        row.extend([
            state(f),
            Value::Float(gripper(f.gripper)),
            Value::Bool(f.holding),
            Value::Int(running.map_or(0, |d| d.clip as i64)),
            Value::Int(running.map_or(0, |d| roles.token(&d.chosen))),
            Value::Vector(action),
            Value::Bool(next.is_none()),
        ]);
        rows.push(row);
    }
    rows
}

/// Where and how to collect.
#[derive(Clone, Debug)]
pub struct Options {
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Seed of the first attempt (attempt k is seeded from `seed` and k).
    pub seed: u64,
    /// Clip counts drawn uniformly per episode (the paper: 1, 2 and 3).
    pub clips: Vec<usize>,
    /// The task file whose host tables (limits, budgets, primitive tables) every episode uses;
    /// its clips are replaced by each episode's sampled layout.
    pub template: PathBuf,
    /// The primitives the expert triggers.
    pub roles: Roles,
    /// How many failures the expert takes before it grasps anew or perturbs.
    pub patience: Patience,
    /// Threads running episodes (at least 1); the datasets are the same for any number.
    pub jobs: usize,
    /// Also write the decisions of episodes that were not routed through every clip to the
    /// selector dataset, flagged `tether/success = false`.
    pub keep_failed: bool,
}

/// The task of one episode: the template with `n` clips sampled from the paper's distribution.
pub fn episode_task(template: &Path, n: usize, layout_seed: u64) -> Result<Task, CollectError> {
    let text = std::fs::read_to_string(template).map_err(|source| TaskError::Read {
        path: template.to_path_buf(),
        source,
    })?;
    episode_task_from(template, &text, n, layout_seed)
}

/// The same with the template's text given (`template` names it in errors and anchors its
/// relative paths).
pub fn episode_task_from(
    template: &Path,
    text: &str,
    n: usize,
    layout_seed: u64,
) -> Result<Task, CollectError> {
    let sampled =
        crate::cell::sample_task(n, layout_seed, false).map_err(|e| TaskError::Invalid {
            path: template.to_path_buf(),
            at: None,
            message: format!("sampled layout: {e}"),
        })?;
    let name = template
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut task = crate::cell::with_layout_text(template, text, &sampled, &name)?;
    // The episode is judged by the simulator; whatever the template says, it runs there.
    task.file.backend = Default::default();
    Ok(task)
}

/// The result of one expert episode with its recording.
pub struct Recorded {
    /// The episode record.
    pub result: EpisodeResult,
    /// Every 5 Hz frame.
    pub frames: Vec<TapFrame>,
    /// Every decision.
    pub decisions: Vec<DecisionRecord>,
    /// A frame that could not be taken, if any.
    pub tap_error: Option<String>,
}

/// Runs one expert episode of `task` from `seed`, recorded.
pub fn record_episode(
    registry: &Registry,
    task: &Task,
    seed: u64,
    perception: Option<&Perception>,
    (roles, patience): (&Roles, Patience),
) -> Result<Recorded, CollectError> {
    let episode = |message: String| CollectError::Episode { seed, message };
    let sim = crate::cell::sim_hardware(task, seed).map_err(episode)?;
    let cameras = CAMERAS.iter().map(|c| c.to_string()).collect();
    let (tap, log) = Tap::new(Box::new(sim), 1.0 / FPS as f64, cameras);
    let mut ctx = HostContext::new(Box::new(tap), task, seed);
    ctx = ctx.with_perception(perception);
    let mut recorder = Recorder::new(
        Expert::new(roles.clone()).with_patience(patience),
        log,
        seed,
    );
    let config = task.selector_config(&task.file.selector.name);
    let result = run_episode(
        registry,
        task,
        &task.file.selector.name,
        &config,
        seed,
        &mut ctx,
        &mut Hooks {
            oracle: Some(&mut recorder),
            classify: Some(crate::verdict::classify),
            ..Default::default()
        },
    )
    .map_err(|e| episode(e.to_string()))?;
    recorder.drain();
    let tap_error = recorder.error.take().or_else(|| recorder.log.error());
    Ok(Recorded {
        result,
        frames: recorder.frames,
        decisions: recorder.decisions,
        tap_error,
    })
}

/// The seed of attempt `attempt`: attempts are seeded by their index, so a resumed collection
/// repeats exactly the attempts after the last one written.
fn attempt_seed(options: &Options, attempt: usize) -> u64 {
    options
        .seed
        .wrapping_mul(0x9e37_79b9)
        .wrapping_add(attempt as u64)
}

/// Runs attempt `attempt`: its clip count and the recorded episode.
fn run_attempt(
    registry: &Registry,
    perception: Option<&Perception>,
    options: &Options,
    attempt: usize,
) -> Result<(usize, Recorded), CollectError> {
    let seed = attempt_seed(options, attempt);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = options.clips[rng.gen_range(0..options.clips.len().max(1))];
    let task = episode_task(&options.template, n, rng.gen())?;
    let _span = tracing::info_span!("expert_episode", attempt, clips = n).entered();
    let rec = record_episode(
        registry,
        &task,
        seed,
        perception,
        (&options.roles, options.patience),
    )?;
    if let Some(e) = &rec.tap_error {
        return Err(CollectError::Episode {
            seed,
            message: format!("recording failed: {e}"),
        });
    }
    Ok((n, rec))
}

fn summary(n: usize, attempt: usize, success: bool) -> EpisodeSummary {
    EpisodeSummary {
        kind: format!("{n}_clips"),
        success,
        attempt: attempt as u64,
    }
}

/// Collects `options.episodes` successful expert episodes into `out/selector` and
/// `out/flat` (new, or continued with [`Output::Resume`] to what an uninterrupted run
/// writes); `on_attempt` is called after each attempt with the report so far.
pub fn collect_selector(
    registry: &Registry,
    perceptions: &[Perception],
    out: &Path,
    options: &Options,
    output: Output,
    mut on_attempt: impl FnMut(&SelectorReport),
) -> Result<SelectorReport, CollectError> {
    let roles = &options.roles;
    let probe = crate::cell::load(&options.template)?;
    let probe_scene = crate::cell::scene(&probe, 0)?;
    let cam = probe_scene.cameras.get(tether_sim::CameraId::Wrist45);
    let size = (cam.width as u32, cam.height as u32);
    let clips_list = options
        .clips
        .iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let command = format!(
        "tether collect selector --episodes {} --seed {} --clips {clips_list} --task {}{}{}",
        options.episodes,
        options.seed,
        options.template.display(),
        options.patience.flags(),
        if options.keep_failed {
            " --keep-failed"
        } else {
            ""
        }
    );
    let vocabulary: Vec<&str> = roles.vocabulary().to_vec();
    let common = json!({
        "seed": options.seed,
        "command": command,
        "cameras": CAMERAS,
        "clips": options.clips,
        "template": options.template,
        "vocabulary": vocabulary,
        "token_of": "vocabulary index + 1; 0 is padding",
        "expert": "cable/src/expert.rs (sees the simulator's truth; episodes not routed through every clip dropped)",
        "failed_episodes": if options.keep_failed {
            "in the selector dataset, meta/episodes tether/success = false (the flat dataset: routed episodes only)"
        } else {
            "dropped"
        },
        "expert_patience": options.patience,
    });
    let mut sel_extra = common.clone();
    sel_extra["kind"] = json!("selector_decisions");
    sel_extra["history"] = json!({"length": HISTORY, "alignment": "right (the last primitive in the last slot), 0 = padding"});
    sel_extra["history_outcome"] = json!("how each primitive of observation.history ended, aligned with it: 1 = succeeded, 2 = did not, 0 = padding");
    sel_extra["label"] = json!("action = token - 1 (index into vocabulary)");
    sel_extra["relabel"] = json!({"frames_before_each_decision": [RELABEL.start(), RELABEL.end()], "flag": "relabelled"});
    let mut flat_extra = common;
    flat_extra["kind"] = json!("flat_episodes");
    flat_extra["action_frame"] = json!("gripper");
    flat_extra["action_units"] = json!(["m/s", "m/s", "m/s", "rad/s", "1 = close"]);
    let task_text = vec!["route the cable through every clip".to_string()];
    let open = match output {
        Output::New => DatasetWriter::create,
        Output::Resume => DatasetWriter::resume,
    };
    // Flat first, then selector, for every episode: a kill between the two leaves flat one
    // episode ahead, which a resume completes by running that attempt again.
    let mut flat = open(
        &out.join("flat"),
        FPS,
        "tether_sim",
        flat_features(size),
        task_text.clone(),
        flat_extra,
    )?;
    let mut selector = open(
        &out.join("selector"),
        FPS,
        "tether_sim",
        selector_features(size),
        task_text,
        sel_extra,
    )?;
    let resume_error = |reason: String| {
        CollectError::Dataset(tether_dataset::DatasetError::Resume {
            path: out.to_path_buf(),
            reason,
        })
    };
    let progress = |w: &DatasetWriter| -> Option<SelectorReport> {
        serde_json::from_value(w.progress().clone()).ok()
    };
    // The selector dataset holds the routed episodes of the flat one and, with `keep_failed`,
    // the failed ones its progress counts; a kill between the two writes of a routed episode
    // leaves flat one routed episode ahead.
    let kept = |w: &DatasetWriter| progress(w).map_or(0, |r| r.kept_failed);
    let routed_in_selector = selector.episodes().saturating_sub(kept(&selector));
    let mut report = match (flat.episodes(), routed_in_selector) {
        (0, 0) if selector.episodes() == 0 => SelectorReport::default(),
        (f, s) if f == s => progress(&selector).ok_or_else(|| {
            resume_error("no record of the collection's attempts: collect anew".into())
        })?,
        (f, s) if f == s + 1 => {
            let ahead = progress(&flat).ok_or_else(|| {
                resume_error("no record of the collection's attempts: collect anew".into())
            })?;
            let attempt = flat
                .last_attempt()
                .ok_or_else(|| resume_error("flat lists no attempt".into()))?
                as usize;
            let (n, rec) = run_attempt(registry, perceptions.first(), options, attempt)?;
            if !rec.result.success {
                return Err(resume_error(format!(
                    "attempt {attempt} does not repeat as it ran (the code or the models changed?): collect anew"
                )));
            }
            selector.set_progress(serde_json::to_value(&ahead).unwrap_or_default());
            selector.write_episode(
                0,
                &selector_rows(roles, n, &rec.decisions),
                summary(n, attempt, true),
            )?;
            ahead
        }
        (f, s) => {
            return Err(resume_error(format!(
                "flat has {f} episodes and selector {s}; they were written together: collect anew"
            )))
        }
    };
    let max_attempts = options.episodes * 10 + 20;
    if report.episodes >= options.episodes {
        return Ok(report);
    }
    // Each worker thread runs its episodes with models of its own (the models' sessions are
    // not shared between episodes running at once); attempts are seeded by their index, so
    // the datasets do not depend on how many threads ran them.
    let mut states: Vec<Option<&Perception>> = (0..options.jobs.max(1))
        .map(|w| (!perceptions.is_empty()).then(|| &perceptions[w % perceptions.len()]))
        .collect();
    let work = |perception: &mut Option<&Perception>, attempt: usize| {
        run_attempt(registry, *perception, options, attempt)
    };
    in_order(report.attempts, &mut states, work, |attempt, (n, rec)| {
        if attempt >= max_attempts {
            return Err(CollectError::TooManyFailures {
                what: "episodes",
                suspects: "the expert, the route model or the scene is",
                written: report.episodes,
                wanted: options.episodes,
                attempts: attempt,
            });
        }
        report.attempts = attempt + 1;
        if !rec.result.success {
            let class = rec
                .result
                .failure_class
                .map(|c| c.to_string())
                .unwrap_or_else(|| "not_routed".into());
            tracing::info!(attempt, class, "episode dropped");
            *report.dropped.entry(class).or_default() += 1;
            if options.keep_failed {
                let sel_rows = selector_rows(roles, n, &rec.decisions);
                let mut next = report.clone();
                next.kept_failed += 1;
                next.decision_rows += sel_rows.len();
                for d in &rec.decisions {
                    *next.labels.entry(d.chosen.clone()).or_default() += 1;
                }
                selector.set_progress(serde_json::to_value(&next).unwrap_or_default());
                selector.write_episode(0, &sel_rows, summary(n, attempt, false))?;
                report = next;
            }
            on_attempt(&report);
            return Ok(ControlFlow::Continue(()));
        }
        let sel_rows = selector_rows(roles, n, &rec.decisions);
        let flat_rows = flat_rows(roles, &rec.frames, &rec.decisions);
        let mut next = report.clone();
        next.episodes += 1;
        next.decision_rows += sel_rows.len();
        next.flat_steps += flat_rows.len();
        *next.by_clips.entry(n).or_default() += 1;
        for d in &rec.decisions {
            *next.labels.entry(d.chosen.clone()).or_default() += 1;
        }
        let p = serde_json::to_value(&next).unwrap_or_default();
        flat.set_progress(p.clone());
        flat.write_episode(0, &flat_rows, summary(n, attempt, true))?;
        selector.set_progress(p);
        selector.write_episode(0, &sel_rows, summary(n, attempt, true))?;
        report = next;
        on_attempt(&report);
        Ok(if report.episodes >= options.episodes {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        })
    })?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim_backend::SimHardware;
    use rand::SeedableRng;
    use tether_runtime::backend::Backend;
    use tether_skill_api::Pose;

    fn backend(seed: u64) -> SimHardware {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = tether_sim::Scene::sample_layout(2, &mut rng);
        let sim = tether_sim::Sim::new(scene, seed).expect("valid scene");
        SimHardware::new(sim, Vec::new())
    }

    /// Moves, a grasp attempt, twists at odd moments and a stop: the calls an episode makes.
    fn script(b: &mut dyn Backend) {
        let p = b.tcp_pose().position;
        b.start_move(Pose::from_xyz_yaw(p[0] - 0.1, p[1] + 0.05, 0.05, 0.3))
            .expect("move");
        b.wait_motion(5.0);
        b.command_gripper(GripperCommand::Close).expect("close");
        b.wait_motion(2.0);
        for k in 0..7 {
            b.command_twist([0.03, -0.02 * k as f64, 0.01], 0.1)
                .expect("twist");
            let t = b.now() + 0.13 + 0.05 * k as f64;
            b.wait_until(t);
        }
        b.stop();
        b.command_gripper(GripperCommand::Open).expect("open");
        b.wait_motion(2.0);
        let t = b.now() + 0.7;
        b.wait_until(t);
    }

    #[test]
    fn recording_at_5_hz_changes_nothing_of_the_episode() {
        let mut plain = backend(3);
        script(&mut plain);
        let cameras = CAMERAS.iter().map(|c| c.to_string()).collect();
        let (mut tap, log) = Tap::new(Box::new(backend(3)), 0.2, cameras);
        script(&mut tap);
        let frames = log.drain();
        assert!(log.error().is_none(), "{:?}", log.error());
        // One frame per period of the episode, moves and braking included.
        let expected = (tap.now() / 0.2).floor() as usize + 1;
        assert!(
            frames.len() + 1 >= expected && frames.len() <= expected,
            "{} frames over {:.2} s",
            frames.len(),
            tap.now()
        );
        assert!(frames.iter().all(|f| f.images.len() == CAMERAS.len()));
        let digest = |b: &dyn Backend| b.simulator().map(|s| s.digest());
        assert_eq!(digest(&plain), digest(&tap), "the tap changed the physics");
        assert_eq!(plain.now(), tap.now());
    }

    #[test]
    fn history_tokens_are_right_aligned_and_keep_the_last_six() {
        let r = Roles::default();
        let h = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(history_tokens(&r, &[]), [0.0; 6]);
        assert_eq!(
            history_tokens(&r, &h(&["pickup", "route"])),
            [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]
        );
        let long = h(&[
            "pickup", "route", "route", "pickup", "route", "route", "perturb",
        ]);
        assert_eq!(
            history_tokens(&r, &long),
            [2.0, 2.0, 1.0, 2.0, 2.0, 3.0],
            "the oldest falls off"
        );
    }
}
