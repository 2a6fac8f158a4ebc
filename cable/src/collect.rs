//! `tether collect route`: seeded demonstrations of the route primitive in the simulator,
//! written as a dataset (LeRobot v3 layout). Failed demonstrations are filtered out, as the
//! paper's operator did.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;
use tether_dataset::{DatasetWriter, EpisodeSummary, Feature, FeatureKind, Value};
use tether_sim::{CordShape, Scene};

use crate::demonstrator::{demonstrate, Demo, DemoKind, ACTION_SCALE, CAMERAS};
use crate::single_clip::{start_backend, task_for, CordMode, Look};

/// The paper's mix: about 800 insertion and 600 recovery demonstrations.
pub const RECOVERY_FRACTION: f64 = 600.0 / 1400.0;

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
}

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
    f.push(Feature::new(
        "action",
        FeatureKind::Vector(names(&["vx", "vy", "vz", "wz"])),
    ));
    f.push(Feature::new("train", FeatureKind::Bool));
    f.push(Feature::new("recovery", FeatureKind::Bool));
    f.push(Feature::new("next.done", FeatureKind::Bool));
    f
}

fn rows(demo: &Demo) -> Vec<Vec<Value>> {
    let n = demo.steps.len();
    demo.steps
        .iter()
        .enumerate()
        .map(|(t, s)| {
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

impl CollectReport {
    fn progress(&self, attempts: usize) -> serde_json::Value {
        json!({"attempts": attempts, "insertion": self.insertion, "recovery": self.recovery})
    }

    fn from_progress(p: &serde_json::Value) -> Option<(Self, usize)> {
        let pair = |k: &str| -> Option<(usize, usize)> {
            let v = p.get(k)?.as_array()?;
            Some((v.first()?.as_u64()? as usize, v.get(1)?.as_u64()? as usize))
        };
        let report = Self {
            insertion: pair("insertion")?,
            recovery: pair("recovery")?,
            ..Self::default()
        };
        Some((report, p.get("attempts")?.as_u64()? as usize))
    }
}

/// Collects `episodes` successful demonstrations into the dataset at `out`, from `seed`;
/// `on_attempt` is called after each attempt with the report so far.
#[allow(clippy::too_many_arguments)] // the collection's options, each a flag of `tether collect`
pub fn collect_route(
    out: &Path,
    output: Output,
    episodes: usize,
    seed: u64,
    recovery_fraction: f64,
    cord: CordMode,
    look: Look,
    mut on_attempt: impl FnMut(&CollectReport),
) -> Result<CollectReport, CollectError> {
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
        "command": format!(
            "tether collect route --episodes {episodes} --seed {seed}{}{}{}",
            if recovery_fraction == RECOVERY_FRACTION {
                String::new()
            } else {
                format!(" --recovery-fraction {recovery_fraction}")
            },
            if cord == CordMode::Fixed { " --fixed-cord" } else { "" },
            if look == Look::Randomised { String::new() } else { format!(" --look {}", look.name()) }
        ),
        "cord": cord,
        "look": look,
        "demonstrator": "cable/src/demonstrator.rs (sees the simulator's truth; failed demonstrations filtered out)",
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
    let (mut report, mut attempt) = match CollectReport::from_progress(writer.progress()) {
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
    report.episodes = writer.episodes();
    report.frames = writer.frames();
    let max_attempts = episodes * 10 + 20;
    while writer.episodes() < episodes {
        if attempt >= max_attempts {
            return Err(CollectError::TooManyFailures {
                what: "demonstrations",
                suspects: "the demonstrator or the scene is",
                written: writer.episodes(),
                wanted: episodes,
                attempts: attempt,
            });
        }
        let trial_seed = seed.wrapping_mul(0x9e37_79b9).wrapping_add(attempt as u64);
        attempt += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(trial_seed);
        let kind = if rng.gen_bool(recovery_fraction.clamp(0.0, 1.0)) {
            DemoKind::Recovery
        } else {
            DemoKind::Insertion
        };
        let shape = if rng.gen_bool(0.5) {
            CordShape::Easy
        } else {
            CordShape::Hard
        };
        let clip = Scene::sample_single_clip_pose(&mut rng);
        let lay = cord.lay(&mut rng);
        let mut scene = Scene::single_clip_laid(clip.clone(), shape, &lay);
        look.apply(&mut scene, trial_seed);
        let mut start = crate::single_clip::sample_route_start(&scene, 0, &mut rng);
        start.yaw += rng.gen_range(-0.2..0.2);
        let task =
            task_for(&clip, toml::Table::new()).map_err(crate::single_clip::ProtocolError::from)?;
        let _span = tracing::info_span!("demonstration", attempt, kind = kind.name()).entered();
        let mut backend = match start_backend(scene, &task, trial_seed, start, None) {
            Ok(b) => b,
            Err(e) => {
                tracing::warn!(error = %e, "demonstration setup failed; skipped");
                continue;
            }
        };
        let demo = demonstrate(&mut backend, kind, &mut rng);
        let tally = match kind {
            DemoKind::Insertion => &mut report.insertion,
            DemoKind::Recovery => &mut report.recovery,
        };
        tally.0 += 1;
        if demo.success && !demo.steps.is_empty() {
            tally.1 += 1;
            writer.set_progress(report.progress(attempt));
            writer.write_episode(
                0,
                &rows(&demo),
                EpisodeSummary {
                    kind: kind.name().into(),
                    success: true,
                    attempt: (attempt - 1) as u64,
                },
            )?;
        }
        report.episodes = writer.episodes();
        report.frames = writer.frames();
        on_attempt(&report);
    }
    Ok(report)
}
