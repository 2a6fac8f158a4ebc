//! `tether collect route`: seeded demonstrations of the route primitive in the simulator,
//! written as a dataset (LeRobot v3 layout). Failed demonstrations are filtered out, as the
//! paper's operator did.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;
use tether_dataset::{DatasetWriter, EpisodeSummary, Feature, FeatureKind, Value};
use tether_sim::{CordShape, Scene};

use tether_runtime::context::HostContext;
use tether_runtime::perception::Perception;
use tether_runtime::registry::Registry;
use tether_skill_api::host::HostHardware;
use tether_skill_api::Pose;

use crate::attempts::in_order;
use crate::demonstrator::{self, Demo, DemoKind, Hook, ACTION_SCALE, CAMERAS};
use crate::expert::Roles;
use crate::single_clip::{start_backend, task_for, CordMode, Look};
use crate::stage::{StageError, Stager};

/// The paper's mix: about 800 insertion and 600 recovery demonstrations.
pub const RECOVERY_FRACTION: f64 = 600.0 / 1400.0;

/// Most wiggles a collection's teacher may make after a failed draw (each is one 5 Hz step of
/// its budget).
pub const MAX_WIGGLES: usize = 10;

/// Why a collection (of route demonstrations or of high-level episodes) stopped.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// A dataset could not be written.
    #[error(transparent)]
    Dataset(#[from] tether_dataset::DatasetError),
    /// A scene could not be set up.
    #[error(transparent)]
    Setup(#[from] crate::single_clip::ProtocolError),
    /// The template task or a sampled layout is not a valid task.
    #[error(transparent)]
    Task(#[from] tether_runtime::task::TaskError),
    /// An episode could not run or be recorded.
    #[error("episode seed {seed}: {message}")]
    Episode {
        /// The episode's seed.
        seed: u64,
        /// What went wrong.
        message: String,
    },
    /// The options contradict each other; nothing was written.
    #[error("{0}")]
    Options(String),
    /// The demonstrator keeps failing.
    #[error(
        "only {written} of {wanted} {what} succeeded in {attempts} attempts; {suspects} broken"
    )]
    TooManyFailures {
        /// What is collected ("demonstrations", "episodes").
        what: &'static str,
        /// What may be broken.
        suspects: &'static str,
        /// Written so far.
        written: usize,
        /// Asked for.
        wanted: usize,
        /// Attempts made.
        attempts: usize,
    },
}

/// What a collection run did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CollectReport {
    /// Episodes written.
    pub episodes: usize,
    /// Steps written.
    pub frames: usize,
    /// Insertion demonstrations attempted and kept.
    pub insertion: (usize, usize),
    /// Recovery demonstrations attempted and kept.
    pub recovery: (usize, usize),
    /// Takeover demonstrations attempted and kept (after a learned route's ticks that left
    /// the cord out).
    pub takeover: (usize, usize),
    /// Takeovers not needed: the learned route had routed the cord when its ticks ran out.
    pub learner_routed: usize,
    /// Demonstrations attempted and kept per clip index (layout scenes; one entry otherwise).
    pub by_clip: Vec<(usize, usize)>,
    /// Layout scenes dropped before the demonstration because staging them failed (a pickup,
    /// an insertion into an earlier clip or a go_next did not do its job).
    pub staging_missed: usize,
}

/// Where route demonstrations are recorded.
#[derive(Clone, Copy)]
pub enum Scenes<'a> {
    /// One clip from the middle region, the cord's fixed end 40 cm to its left, the cord
    /// grasped about 6 cm beyond the clip and carried into the route start box.
    SingleClip,
    /// The paper's: each clip of `clips`-clip layouts from its distribution in turn (drawn per
    /// demonstration), the clips before it routed and the cord picked up at its marker and
    /// carried to the route start by the real `pickup`, as the route primitive meets it in an
    /// episode ([`crate::stage`]).
    Layouts {
        /// Where the pickup and go_next plugins come from.
        registry: &'a Registry,
        /// The task file whose host tables every scene uses; by default [`DEFAULT_HOST`].
        template: Option<&'a Path>,
        /// Clips per layout.
        clips: usize,
    },
}

impl Scenes<'_> {
    /// Its name in the dataset metadata.
    pub fn name(&self) -> String {
        match self {
            Scenes::SingleClip => "single_clip".into(),
            Scenes::Layouts { clips, .. } => format!("layouts_{clips}_clips"),
        }
    }
}

/// Ticks a learned route runs before the teacher takes over, drawn per takeover: from its
/// approach to the press through three of its press-and-draw cycles (about 13 ticks each).
pub const LEARNER_TICKS: std::ops::RangeInclusive<u32> = 4..=40;

/// Where the teacher takes over from a learned route.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Handover {
    /// After a number of ticks drawn from [`LEARNER_TICKS`]: the teacher lifts (not for
    /// training) and tries anew from its own hover.
    #[default]
    Ticks,
    /// As the learner begins to press ([`demonstrator::pressing`], within the last of
    /// [`LEARNER_TICKS`]): the teacher's rule applied from the learner's own position, every
    /// step for training ([`demonstrator::take_over_at_press`]). A learner that never gets
    /// that low is taken over as with [`Handover::Ticks`].
    Press,
}

impl Handover {
    /// The name `tether collect route --takeover-at` takes.
    pub fn name(self) -> &'static str {
        match self {
            Handover::Ticks => "ticks",
            Handover::Press => "press",
        }
    }
}

/// Demonstrations that start where a learned route left the arm ([`DemoKind::Takeover`]):
/// the teacher's labels on the learner's own states, as in DAgger.
#[derive(Clone, Copy)]
pub struct Takeover<'a> {
    /// Share of all demonstrations that are takeovers.
    pub fraction: f64,
    /// Where the teacher takes over.
    pub at: Handover,
    /// The learned route's models directory (recorded in the dataset).
    pub models: &'a Path,
    /// Its models loaded, one copy per job (at least one).
    pub perceptions: &'a [Perception],
}

/// How a route collection draws its demonstrations.
#[derive(Clone, Copy)]
pub struct RouteOptions<'a> {
    /// Successful demonstrations wanted.
    pub episodes: usize,
    /// Seed of the first attempt.
    pub seed: u64,
    /// Share of recovery demonstrations.
    pub recovery_fraction: f64,
    /// How the cord is laid (single-clip scenes; layouts lay it as episodes do).
    pub cord: CordMode,
    /// How the scenes look.
    pub look: Look,
    /// Where the demonstrations are recorded.
    pub scenes: Scenes<'a>,
    /// Threads running attempts (at least 1); the dataset is the same for any number.
    pub jobs: usize,
    /// Takeover demonstrations (layout scenes only).
    pub takeover: Option<Takeover<'a>>,
    /// When the demonstrator hooks the cord.
    pub hook: Hook,
    /// The demonstrator's press (`press_x`, `retry_closer`, `press_within`) and `wiggles`;
    /// the rest must be the route data's teacher (`Knobs::default()`), which the recorded
    /// command assumes.
    pub knobs: demonstrator::Knobs,
}

impl RouteOptions<'_> {
    /// The command that reproduces the collection.
    fn command(&self) -> String {
        let mut c = format!(
            "tether collect route --episodes {} --seed {}",
            self.episodes, self.seed
        );
        if self.recovery_fraction != RECOVERY_FRACTION {
            c += &format!(" --recovery-fraction {}", self.recovery_fraction);
        }
        if self.cord == CordMode::Fixed {
            c += " --fixed-cord";
        }
        if self.look != Look::Randomised {
            c += &format!(" --look {}", self.look.name());
        }
        if self.hook != Hook::default() {
            c += &format!(" --hook {}", self.hook.name());
        }
        let k = &self.knobs;
        if k.press_x != demonstrator::PRESS_X {
            c += &format!(" --press-x {}", k.press_x);
        }
        if k.retry_closer != demonstrator::RETRY_CLOSER {
            c += &format!(" --retry-closer {}", k.retry_closer);
        }
        if k.press_within != demonstrator::ARRIVED {
            c += &format!(" --press-within {}", k.press_within);
        }
        if k.wiggles != demonstrator::WIGGLES {
            c += &format!(" --wiggles {}", k.wiggles);
        }
        if let Some(t) = self.takeover {
            c += &format!(
                " --takeover {} --takeover-fraction {}",
                t.models.display(),
                t.fraction
            );
            if t.at != Handover::default() {
                c += &format!(" --takeover-at {}", t.at.name());
            }
        }
        match self.scenes {
            Scenes::SingleClip => c += " --single-clip",
            Scenes::Layouts {
                template, clips, ..
            } => {
                if clips != 3 {
                    c += &format!(" --clips {clips}");
                }
                if let Some(t) = template {
                    c += &format!(" --task {}", t.display());
                }
            }
        }
        c
    }
}

/// The host tables of layout scenes unless a task file is given: the host's defaults, and
/// `pickup` carrying the cord to the route start as the default task's does.
pub const DEFAULT_HOST: &str = r#"
[selector]
name = "state_machine"

[primitives.pickup]
carry_to_route_start = true
"#;

/// The name [`DEFAULT_HOST`] goes by in messages.
pub const DEFAULT_HOST_NAME: &str = "<tether collect route defaults>";

fn features(size: (u32, u32)) -> Vec<Feature> {
    let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut f: Vec<Feature> = CAMERAS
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
        .collect();
    f.push(Feature::new(
        "observation.state",
        FeatureKind::Vector(names(&["x", "y", "z", "yaw"])),
    ));
    f.push(Feature::new("observation.z", FeatureKind::Float));
    f.push(Feature::new("observation.clip_index", FeatureKind::Int));
    f.push(Feature::new("observation.clip_count", FeatureKind::Int));
    f.push(Feature::new(
        "observation.cord_from",
        FeatureKind::Vector(names(&["x", "y"])),
    ));
    f.push(Feature::new(
        "observation.tcp_in_clip",
        FeatureKind::Vector(names(&["x", "y", "yaw"])),
    ));
    f.push(Feature::new("observation.presses", FeatureKind::Int));
    f.push(Feature::new(
        "action",
        FeatureKind::Vector(names(&["vx", "vy", "vz", "wz"])),
    ));
    f.push(Feature::new("train", FeatureKind::Bool));
    f.push(Feature::new("recovery", FeatureKind::Bool));
    f.push(Feature::new("next.done", FeatureKind::Bool));
    f
}

fn rows(demo: &Demo, clip: usize, clips: usize) -> Vec<Vec<Value>> {
    let n = demo.steps.len();
    // The route plugin's count over the same heights: the demonstration starts where a route
    // call starts. A takeover's count leaves out the learned route's ticks before it (it
    // hands over as the learner begins its first press, or after a lift).
    let presses = tether_skill_api::presses(demo.steps.iter().map(|s| s.tcp[2]));
    demo.steps
        .iter()
        .zip(presses)
        .enumerate()
        .map(|(t, (s, presses))| {
            let mut row: Vec<Value> = s
                .images
                .iter()
                .map(|im| Value::Rgb {
                    width: im.width,
                    height: im.height,
                    data: im.data.to_vec(),
                })
                .collect();
            row.push(Value::Vector(s.tcp.iter().map(|x| *x as f32).collect()));
            row.push(Value::Float(s.tcp[2] as f32));
            row.push(Value::Int(clip as i64));
            row.push(Value::Int(clips as i64));
            row.push(Value::Vector(
                s.cord_from.iter().map(|x| *x as f32).collect(),
            ));
            row.push(Value::Vector(
                s.tcp_in_clip.iter().map(|x| *x as f32).collect(),
            ));
            row.push(Value::Int(i64::from(presses)));
            row.push(Value::Vector(s.action.iter().map(|x| *x as f32).collect()));
            row.push(Value::Bool(s.train));
            row.push(Value::Bool(demo.kind == DemoKind::Recovery));
            row.push(Value::Bool(t + 1 == n));
            row
        })
        .collect()
}

/// How a collection run treats its output directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    /// A new dataset (the directory must not exist or be empty).
    New,
    /// Continue the dataset there, started with the same options: the result is the
    /// dataset an uninterrupted run would have written.
    Resume,
}

/// Whether a demonstration is written: it succeeded and has steps.
fn is_kept(demo: &Demo) -> bool {
    demo.success && !demo.steps.is_empty()
}

impl CollectReport {
    /// Counts one demonstration as attempted, and as kept when it succeeded; says whether
    /// it is kept.
    fn tally(&mut self, clip: usize, demo: &Demo) -> bool {
        let tally = match demo.kind {
            DemoKind::Insertion => &mut self.insertion,
            DemoKind::Recovery => &mut self.recovery,
            DemoKind::Takeover => &mut self.takeover,
        };
        let kept = is_kept(demo);
        tally.0 += 1;
        tally.1 += usize::from(kept);
        self.by_clip[clip].0 += 1;
        self.by_clip[clip].1 += usize::from(kept);
        kept
    }

    fn progress(&self, attempts: usize) -> serde_json::Value {
        json!({"attempts": attempts, "insertion": self.insertion, "recovery": self.recovery,
               "takeover": self.takeover, "learner_routed": self.learner_routed,
               "by_clip": self.by_clip, "staging_missed": self.staging_missed})
    }

    fn from_progress(p: &serde_json::Value) -> Option<(Self, usize)> {
        let pair = |k: &str| -> Option<(usize, usize)> {
            let v = p.get(k)?.as_array()?;
            Some((v.first()?.as_u64()? as usize, v.get(1)?.as_u64()? as usize))
        };
        let by_clip = match p.get("by_clip") {
            Some(v) => serde_json::from_value(v.clone()).ok()?,
            None => Vec::new(),
        };
        let report = Self {
            insertion: pair("insertion")?,
            recovery: pair("recovery")?,
            // Absent in collections made before takeovers existed.
            takeover: pair("takeover").unwrap_or_default(),
            learner_routed: p
                .get("learner_routed")
                .and_then(|v| v.as_u64())
                .unwrap_or(0) as usize,
            by_clip,
            staging_missed: p
                .get("staging_missed")
                .and_then(|v| v.as_u64())
                .unwrap_or(0) as usize,
            ..Self::default()
        };
        Some((report, p.get("attempts")?.as_u64()? as usize))
    }
}

/// Collects `options.episodes` successful demonstrations into the dataset at `out`;
/// `on_attempt` is called after each attempt with the report so far.
pub fn collect_route(
    out: &Path,
    output: Output,
    options: &RouteOptions<'_>,
    mut on_attempt: impl FnMut(&CollectReport),
) -> Result<CollectReport, CollectError> {
    let RouteOptions {
        episodes,
        seed,
        recovery_fraction,
        cord,
        look,
        scenes,
        jobs,
        takeover,
        hook,
        knobs,
    } = *options;
    let demonstrator::Knobs {
        press_x,
        retry_closer,
        press_within,
        wiggles,
        ..
    } = knobs;
    // Only the press and the wiggles are collection options: a teacher that aims elsewhere or
    // sees less is a measurement (examples/teacher_episodes), and the recorded command could
    // not name it.
    if knobs
        != (demonstrator::Knobs {
            press_x,
            retry_closer,
            press_within,
            wiggles,
            ..demonstrator::Knobs::default()
        })
    {
        return Err(CollectError::Options(format!(
            "the route data's teacher sees the truth in the true frame with the default budget; \
             only its press and wiggles may change (got {knobs:?})"
        )));
    }
    if wiggles > MAX_WIGGLES {
        return Err(CollectError::Options(format!(
            "--wiggles {wiggles}: use 0 to {MAX_WIGGLES} (the default is {})",
            demonstrator::WIGGLES
        )));
    }
    // The fingers meet the jaws' end 12 mm past the clip; past 5 cm the press misses the
    // slot's mouth (the draw ends at 5.8 cm at the nearest).
    let last_press = press_x - retry_closer * (demonstrator::TRIES - 1) as f64;
    if !(press_x <= 0.05 && last_press >= 0.015 && retry_closer >= 0.0) {
        return Err(CollectError::Options(format!(
            "--press-x {press_x} with --retry-closer {retry_closer}: every try must press 15-50 mm \
             past the clip (the last at {:.1} mm) and no retry further out; the default is {} and {}",
            last_press * 1e3,
            demonstrator::PRESS_X,
            demonstrator::RETRY_CLOSER
        )));
    }
    // Within 0.5 mm the tremor keeps the press from arriving; looser than the default, the
    // draw would begin above the jaws.
    if !(0.0005..=demonstrator::ARRIVED).contains(&press_within) {
        return Err(CollectError::Options(format!(
            "--press-within {press_within}: use 0.0005 to {} m (the default)",
            demonstrator::ARRIVED
        )));
    }
    if let Some(t) = takeover {
        // A takeover runs the task's learned route in a layout episode; single-clip scenes
        // have no task, and ignoring the request would write a dataset without takeovers.
        if matches!(scenes, Scenes::SingleClip) {
            return Err(CollectError::Options(
                "takeover demonstrations need layout scenes: leave out --single-clip".into(),
            ));
        }
        if t.perceptions.is_empty() {
            return Err(CollectError::Options(
                "takeover demonstrations need the learned route's models loaded".into(),
            ));
        }
    }
    let probe = Scene::single_clip(
        tether_sim::ClipSpec {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        },
        CordShape::Easy,
    );
    let cam = probe.cameras.get(tether_sim::CameraId::Wrist45);
    let size = (cam.width as u32, cam.height as u32);
    let extra = json!({
        "kind": "route_demonstrations",
        "action_frame": "gripper",
        "action_units": ["m/s", "m/s", "m/s", "rad/s"],
        "action_scale": ACTION_SCALE,
        "cameras": CAMERAS,
        "seed": seed,
        "command": options.command(),
        "cord": cord,
        "look": look,
        "scenes": scenes.name(),
        "demonstrator": "cable/src/demonstrator.rs (sees the simulator's truth; failed demonstrations filtered out)",
        "takeover": takeover.map(|t| json!({
            "models": t.models,
            "fraction": t.fraction,
            "at": t.at.name(),
            "learner_ticks": [LEARNER_TICKS.start(), LEARNER_TICKS.end()],
        })),
    });
    let open = match output {
        Output::New => DatasetWriter::create,
        Output::Resume => DatasetWriter::resume,
    };
    let mut writer = open(
        out,
        5,
        "tether_sim",
        features(size),
        vec!["route the cable into the clip".into()],
        extra,
    )?;
    // Attempts are seeded by their index, so a resumed run repeats exactly the attempts
    // after the last episode written.
    let (mut report, attempt) = match CollectReport::from_progress(writer.progress()) {
        Some(p) => p,
        None if writer.episodes() == 0 => (CollectReport::default(), 0),
        None => {
            return Err(tether_dataset::DatasetError::Resume {
                path: out.join("meta/info.json"),
                reason: "no record of the collection's attempts: collect anew".into(),
            }
            .into())
        }
    };
    let clips = match scenes {
        Scenes::SingleClip => 1,
        Scenes::Layouts { clips, .. } => clips.max(1),
    };
    report.by_clip.resize(clips, (0, 0));
    let (host_path, host_text) = match scenes {
        Scenes::Layouts {
            template: Some(t), ..
        } => (
            t.to_path_buf(),
            std::fs::read_to_string(t).map_err(|source| tether_runtime::task::TaskError::Read {
                path: t.to_path_buf(),
                source,
            })?,
        ),
        _ => (PathBuf::from(DEFAULT_HOST_NAME), DEFAULT_HOST.to_string()),
    };
    // Demonstrations of the attempt to resume at that were written before the stop.
    let mut written_of_attempt = writer
        .progress()
        .get("written_of_attempt")
        .and_then(|v| v.as_u64())
        .unwrap_or(0) as usize;
    report.episodes = writer.episodes();
    report.frames = writer.frames();
    let max_attempts = episodes * 10 + 20;
    if writer.episodes() >= episodes {
        return Ok(report);
    }
    // Every attempt is a function of its index alone (its seed), so attempts can run ahead on
    // other threads while this one writes them in order.
    let work =
        |perception: &mut Option<&Perception>, attempt: usize| -> Result<Tried, CollectError> {
            let trial_seed = seed.wrapping_mul(0x9e37_79b9).wrapping_add(attempt as u64);
            let mut rng = ChaCha8Rng::seed_from_u64(trial_seed);
            let _span = tracing::info_span!("demonstration", attempt).entered();
            let kinds = Kinds {
                recovery: recovery_fraction,
                hook,
                knobs,
                takeover: takeover
                    .zip(*perception)
                    .map(|(t, p)| (t.fraction, t.at, p)),
            };
            match scenes {
                Scenes::SingleClip => single_clip_attempt(cord, look, trial_seed, &mut rng, kinds),
                Scenes::Layouts {
                    registry, clips, ..
                } => layout_attempt(
                    registry,
                    (host_path.as_path(), host_text.as_str()),
                    clips,
                    look,
                    trial_seed,
                    &mut rng,
                    kinds,
                ),
            }
        };
    // One copy of the learned route's models per thread.
    let mut states: Vec<Option<&Perception>> = (0..jobs.max(1))
        .map(|w| takeover.map(|t| &t.perceptions[w % t.perceptions.len()]))
        .collect();
    in_order(attempt, &mut states, work, |attempt, tried| {
        if attempt >= max_attempts {
            return Err(CollectError::TooManyFailures {
                what: "demonstrations",
                suspects: "the demonstrator or the scene is",
                written: writer.episodes(),
                wanted: episodes,
                attempts: attempt,
            });
        }
        // The tallies before this attempt: what a write in its middle records, so that a
        // resume, which runs the attempt again, counts it once.
        let before = report.clone();
        report.staging_missed += usize::from(tried.missed);
        report.learner_routed += tried.learner_routed;
        let last_kept = tried.demos.iter().rposition(|(_, d)| is_kept(d));
        // Demonstrations are tallied as they are reached: those after the one that completes
        // the collection were made but are neither written nor counted, so the kept counts
        // add up to the episodes written.
        let mut kept = 0;
        for (i, (clip, demo)) in tried.demos.iter().enumerate() {
            if writer.episodes() >= episodes {
                break;
            }
            if !report.tally(*clip, demo) {
                continue;
            }
            kept += 1;
            if kept <= written_of_attempt {
                continue;
            }
            // After the attempt's last demonstration a resume goes on with the next attempt,
            // with the failures that end the attempt counted unless this write completes the
            // collection; after any other (the collection may end there, to be extended later)
            // it runs this one again and writes what follows.
            let progress = if Some(i) == last_kept {
                let mut after = report.clone();
                if writer.episodes() + 1 < episodes {
                    for (c, d) in &tried.demos[i + 1..] {
                        after.tally(*c, d);
                    }
                }
                after.progress(attempt + 1)
            } else {
                let mut p = before.progress(attempt);
                p["written_of_attempt"] = json!(kept);
                p
            };
            writer.set_progress(progress);
            writer.write_episode(
                0,
                &rows(demo, *clip, clips),
                EpisodeSummary {
                    kind: demo.kind.name().into(),
                    success: true,
                    attempt: attempt as u64,
                },
            )?;
        }
        written_of_attempt = 0;
        report.episodes = writer.episodes();
        report.frames = writer.frames();
        on_attempt(&report);
        Ok(if writer.episodes() >= episodes {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        })
    })?;
    Ok(report)
}

/// What one attempt tried: every demonstration made, with its clip, and whether setting
/// its scene up failed before one could be made (or, in a layout, before the next clip).
#[derive(Default)]
struct Tried {
    demos: Vec<(usize, Demo)>,
    missed: bool,
    /// Clips a learned route routed before its takeover.
    learner_routed: usize,
}

/// How a layout attempt draws the kind of each demonstration.
#[derive(Clone, Copy)]
struct Kinds<'a> {
    /// Share of recovery demonstrations among those that are not takeovers.
    recovery: f64,
    /// Share of takeovers, where they hand over, and the learned route's models.
    takeover: Option<(f64, Handover, &'a Perception)>,
    /// When the demonstrator hooks.
    hook: Hook,
    /// Where it presses.
    knobs: demonstrator::Knobs,
}

/// The kind of the next demonstration. Without takeovers it draws exactly what collections
/// before them drew, so their datasets stay reproducible.
fn draw_kind(rng: &mut impl Rng, recovery_fraction: f64, takeover: Option<f64>) -> DemoKind {
    if takeover.is_some_and(|f| rng.gen_bool(f.clamp(0.0, 1.0))) {
        return DemoKind::Takeover;
    }
    if rng.gen_bool(recovery_fraction.clamp(0.0, 1.0)) {
        DemoKind::Recovery
    } else {
        DemoKind::Insertion
    }
}

/// Turns the start's yaw by up to 0.2 rad either way, as a person's start varies.
fn yaw_jitter(rng: &mut impl Rng) -> f64 {
    rng.gen_range(-0.2..0.2)
}

/// One demonstration on a single-clip scene, the arm at a start drawn from the route start
/// box.
fn single_clip_attempt(
    cord: CordMode,
    look: Look,
    trial_seed: u64,
    rng: &mut ChaCha8Rng,
    kinds: Kinds<'_>,
) -> Result<Tried, CollectError> {
    // Takeovers are refused for single-clip scenes before any attempt runs.
    let kind = draw_kind(rng, kinds.recovery, None);
    let shape = if rng.gen_bool(0.5) {
        CordShape::Easy
    } else {
        CordShape::Hard
    };
    let clip = Scene::sample_single_clip_pose(rng);
    let lay = cord.lay(rng);
    let mut scene = Scene::single_clip_laid(clip.clone(), shape, &lay);
    look.apply(&mut scene, trial_seed);
    let mut start = crate::single_clip::sample_route_start(&scene, 0, rng);
    start.yaw += yaw_jitter(rng);
    let task =
        task_for(&clip, toml::Table::new()).map_err(crate::single_clip::ProtocolError::from)?;
    Ok(match start_backend(scene, &task, trial_seed, start, None) {
        Ok(mut b) => Tried {
            demos: vec![(
                0,
                demonstrator::demonstrate_in(&mut b, 0, kind, kinds.hook, kinds.knobs, rng),
            )],
            ..Tried::default()
        },
        Err(e) => {
            tracing::warn!(error = %e, "demonstration setup failed; skipped");
            Tried {
                missed: true,
                ..Tried::default()
            }
        }
    })
}

/// Demonstrations on every clip of a layout sampled from the paper's distribution, in
/// order, as an episode reaches them: at each clip the real `pickup` grasps the cord at the
/// marker and carries it to the route start, the start's yaw is turned as
/// [`single_clip_attempt`] turns it, the demonstrator inserts, and the real `go_next` moves
/// on. A takeover first runs the task's `route` primitive on the learned models for a drawn
/// number of ticks; if that routed the cord no demonstration is made there. The layout ends
/// at the first failure.
fn layout_attempt(
    registry: &Registry,
    host: (&Path, &str),
    clips: usize,
    look: Look,
    trial_seed: u64,
    rng: &mut ChaCha8Rng,
    kinds: Kinds<'_>,
) -> Result<Tried, CollectError> {
    let (path, text) = host;
    let task = crate::collect_selector::episode_task_from(path, text, clips, rng.gen())?;
    let scene = crate::cell::scene_with_look(&task, trial_seed, look)?;
    let fatal = |e: StageError| CollectError::Episode {
        seed: trial_seed,
        message: e.to_string(),
    };
    let mut stager =
        Stager::new(registry, &task, scene, trial_seed, &Roles::default()).map_err(fatal)?;
    let mut tried = Tried::default();
    // A step that missed ends the layout (counted); one that could not run ends the collection.
    let staged = |step: Result<(), StageError>, tried: &mut Tried| match step {
        Ok(()) => Ok(true),
        Err(StageError::Missed { clip, what }) => {
            tracing::debug!(clip, what, "staging missed; layout ends");
            tried.missed = true;
            Ok(false)
        }
        Err(e) => Err(fatal(e)),
    };
    for clip in 0..clips {
        let kind = draw_kind(rng, kinds.recovery, kinds.takeover.map(|(f, ..)| f));
        let _span = tracing::info_span!("clip", index = clip, kind = kind.name()).entered();
        if !staged(stager.pickup(clip), &mut tried)? {
            break;
        }
        let tcp = stager.ctx.tcp_pose();
        let turned = Pose::from_xyz_yaw(
            tcp.position[0],
            tcp.position[1],
            tcp.position[2],
            tcp.yaw() + yaw_jitter(rng),
        );
        if let Err(e) = stager.ctx.move_to(turned) {
            tracing::debug!(error = %e, "start turn refused; layout ends");
            tried.missed = true;
            break;
        }
        // Whether the learned route routed the cord itself, and whether it stopped pressing.
        let (learner_routed, at_press) = match kinds.takeover {
            Some((_, at, perception)) if kind == DemoKind::Takeover => {
                let ticks = match at {
                    Handover::Ticks => rng.gen_range(LEARNER_TICKS),
                    Handover::Press => *LEARNER_TICKS.end(),
                };
                let mut until =
                    |ctx: &HostContext| at == Handover::Press && demonstrator::pressing(ctx, clip);
                stager.ctx.set_perception(Some(perception));
                let ran = stager.run_until(registry, &task, "route", ticks, &mut until);
                stager.ctx.set_perception(None);
                let (ran, outcome) = ran.map_err(fatal)?;
                tracing::debug!(ran, %outcome, "learned route ran; the teacher takes over");
                let routed = stager
                    .ctx
                    .judge()
                    .is_some_and(|r| r.get(clip).copied().unwrap_or(false));
                let at_press = at == Handover::Press && demonstrator::pressing(&stager.ctx, clip);
                (routed, at_press)
            }
            _ => (false, false),
        };
        let success = if learner_routed {
            tried.learner_routed += 1;
            true
        } else {
            let demo = if at_press {
                demonstrator::take_over_at_press(
                    &mut stager.ctx,
                    clip,
                    kinds.hook,
                    kinds.knobs,
                    rng,
                )
            } else {
                demonstrator::demonstrate_in(
                    &mut stager.ctx,
                    clip,
                    kind,
                    kinds.hook,
                    kinds.knobs,
                    rng,
                )
            };
            let success = demo.success;
            tried.demos.push((clip, demo));
            success
        };
        if !success || clip + 1 == clips {
            break;
        }
        if !staged(stager.go_next(clip), &mut tried)? {
            break;
        }
    }
    Ok(tried)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options<'a>(scenes: Scenes<'a>, takeover: Option<Takeover<'a>>) -> RouteOptions<'a> {
        RouteOptions {
            episodes: 1,
            seed: 0,
            recovery_fraction: 0.0,
            cord: CordMode::Fixed,
            look: Look::Randomised,
            scenes,
            jobs: 1,
            takeover,
            hook: Hook::Steep,
            knobs: demonstrator::Knobs::default(),
        }
    }

    #[test]
    fn the_recorded_command_names_where_the_teacher_presses_only_when_it_is_not_the_default() {
        let default = options(Scenes::SingleClip, None);
        assert!(
            !default.command().contains("--press-x"),
            "{}",
            default.command()
        );
        assert!(
            !default.command().contains("--wiggles"),
            "{}",
            default.command()
        );
        let closer = RouteOptions {
            knobs: demonstrator::Knobs {
                press_x: 0.024,
                retry_closer: 0.002,
                press_within: 0.002,
                wiggles: 0,
                ..demonstrator::Knobs::default()
            },
            ..default
        };
        let c = closer.command();
        assert!(
            c.contains(" --press-x 0.024 --retry-closer 0.002 --press-within 0.002 --wiggles 0"),
            "{c}"
        );
    }

    #[test]
    fn a_press_outside_the_slots_reach_is_refused_before_anything_is_written() {
        let out = std::env::temp_dir().join(format!("tether-press-x-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        for (press_x, retry_closer, within, flag) in [
            (0.02, 0.003, 0.005, "--press-x"),
            (0.06, 0.0, 0.005, "--press-x"),
            (0.03, -0.001, 0.005, "--press-x"),
            (0.028, 0.003, 0.0001, "--press-within"),
            (0.028, 0.003, 0.01, "--press-within"),
        ] {
            let o = RouteOptions {
                knobs: demonstrator::Knobs {
                    press_x,
                    retry_closer,
                    press_within: within,
                    ..demonstrator::Knobs::default()
                },
                ..options(Scenes::SingleClip, None)
            };
            match collect_route(&out, Output::New, &o, |_| {}) {
                Err(CollectError::Options(m)) => assert!(m.contains(flag), "{m}"),
                other => panic!("{press_x} {retry_closer} {within}: {other:?}"),
            }
            assert!(!out.exists(), "nothing written");
        }
        // A teacher that sees less than the truth would be recorded as the default one.
        let blind = demonstrator::Knobs {
            sight: demonstrator::CordSight::Blind,
            ..demonstrator::Knobs::default()
        };
        let restless = demonstrator::Knobs {
            wiggles: MAX_WIGGLES + 1,
            ..demonstrator::Knobs::default()
        };
        for (knobs, says) in [(blind, "only its press"), (restless, "--wiggles")] {
            let o = RouteOptions {
                knobs,
                ..options(Scenes::SingleClip, None)
            };
            match collect_route(&out, Output::New, &o, |_| {}) {
                Err(CollectError::Options(m)) => assert!(m.contains(says), "{m}"),
                other => panic!("{knobs:?}: {other:?}"),
            }
            assert!(!out.exists(), "nothing written");
        }
    }

    #[test]
    fn the_recorded_command_names_the_hook_rule_only_when_it_is_not_the_default() {
        let steep = options(Scenes::SingleClip, None);
        assert!(!steep.command().contains("--hook"), "{}", steep.command());
        let always = RouteOptions {
            hook: Hook::Always,
            ..steep
        };
        assert!(
            always.command().contains(" --hook always"),
            "{}",
            always.command()
        );
    }

    #[test]
    fn takeovers_on_single_clip_scenes_are_refused_before_anything_is_written() {
        let dir =
            std::env::temp_dir().join(format!("tether-takeover-single-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let takeover = Takeover {
            fraction: 0.5,
            at: Handover::Ticks,
            models: Path::new("models/route"),
            perceptions: &[],
        };
        let opts = options(Scenes::SingleClip, Some(takeover));
        let err = collect_route(&dir, Output::New, &opts, |_| {}).err();
        assert!(
            matches!(&err, Some(CollectError::Options(m)) if m.contains("--single-clip")),
            "{err:?}"
        );
        assert!(
            !dir.exists(),
            "a refused collection created {}",
            dir.display()
        );
    }
}
