//! The single-clip protocol of the paper's Table II: one clip from the training distribution,
//! the cord grasped and shaped easy or hard, the gripper placed about 5 cm beyond the clip,
//! then one route primitive for at most 50 ticks, judged by the simulator.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tether_sim::{ClipSpec, CordLay, CordShape, Pose4, Scene, Sim, Vec3};
use tether_skill_api::host::HostHardware;
use tether_skill_api::{Pose, StartBox};

use tether_runtime::context::HostContext;
use tether_runtime::perception::Perception;
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{deadline_of, run_primitive, Calls};
use tether_runtime::task::{Task, TaskError, TaskFile};

use crate::cell::{CellTables, ClipEntry, Colour, CordEntry};
use crate::sim_backend::SimHardware;

/// Why a protocol run (single-clip trials, demonstrations, bench scenes) could not go on.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The simulator refused the scene.
    #[error(transparent)]
    Sim(#[from] tether_sim::SimError),
    /// The task around the scene is not valid.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// Models could not be loaded.
    #[error(transparent)]
    Models(#[from] tether_inference::InferenceError),
    /// The gripper could not be brought to the start pose.
    #[error("could not reach the start pose: {0}")]
    Start(String),
    /// A primitive could not be set up.
    #[error("primitive {name}: {reason}")]
    Primitive {
        /// The primitive.
        name: String,
        /// Why, and what to do.
        reason: String,
    },
}

/// Ticks a route primitive gets per trial (the paper's 50 timesteps).
pub const TICKS: u32 = 50;

/// How the cord is laid at the start of each trial (and each demonstration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CordMode {
    /// Laid anew each time within `CordLay`'s bounds, as a person puts it down by hand: the
    /// paper's trials of one position and shape differ (7 of 25 for its scripted baseline).
    #[default]
    Laid,
    /// Exactly the nominal shape every time.
    Fixed,
}

impl CordMode {
    /// The lay of one trial, drawn from `rng` when laid anew.
    pub fn lay(self, rng: &mut impl Rng) -> CordLay {
        match self {
            CordMode::Laid => CordLay::sample(rng),
            CordMode::Fixed => CordLay::default(),
        }
    }
}

/// How the scene looks in each trial (and each demonstration).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Look {
    /// Drawn anew from the trial's seed: light, colours, sensor noise, camera mounts
    /// (`Scene::randomise_look`), as a policy must expect from real cameras.
    #[default]
    Randomised,
    /// The simulator's nominal look every time.
    Nominal,
    /// Light, colours and sensor noise drawn as `Randomised` draws them, every camera where
    /// the rig mounts it: for a cell whose cameras are calibrated to the simulator's.
    FixedMounts,
}

/// Added to a trial's seed for its look, so that drawing the look leaves every other draw
/// of the trial as it was.
pub const LOOK_SALT: u64 = 0x100c_0000_5eed;

impl Look {
    /// Gives `scene` the look of the trial with seed `seed`.
    pub fn apply(self, scene: &mut Scene, seed: u64) {
        match self {
            Look::Randomised => scene.randomise_look(seed ^ LOOK_SALT),
            Look::FixedMounts => scene.randomise_appearance(seed ^ LOOK_SALT),
            Look::Nominal => {}
        }
    }

    /// Its name on the command line (`--look`).
    pub fn name(self) -> &'static str {
        match self {
            Look::Randomised => "randomised",
            Look::Nominal => "nominal",
            Look::FixedMounts => "fixed-mounts",
        }
    }
}

/// A task file around one clip of a single-clip scene (for limits, workspace, estimation),
/// with `primitives`' configuration tables.
pub fn task_for(clip: &ClipSpec, primitives: toml::Table) -> Result<Task, TaskError> {
    let mut file = TaskFile::with_selector("state_machine");
    file.description = "single clip (paper Table II protocol)".into();
    let cell = CellTables {
        clips: vec![ClipEntry {
            x: clip.x,
            y: clip.y,
            yaw_deg: clip.yaw.to_degrees(),
            marker: Colour::Named("red".into()),
        }],
        cord: CordEntry::default(),
        cameras: None,
        // The protocol builds its scenes itself and gives them their look (`Look`).
        appearance: Default::default(),
        simulator: Default::default(),
    };
    let path = Path::new("<single-clip protocol>");
    let invalid = |e: toml::ser::Error| TaskError::Invalid {
        path: path.to_path_buf(),
        at: None,
        message: e.to_string(),
    };
    file.cell = toml::Table::try_from(&cell).map_err(invalid)?;
    file.primitives = primitives
        .into_iter()
        .filter_map(|(k, v)| v.as_table().map(|t| (k, t.clone())))
        .collect();
    let text = toml::to_string(&file).map_err(invalid)?;
    let mut task = crate::cell::parse(path, &text)?;
    task.name = "single_clip".into();
    Ok(task)
}

/// A host context over a settled simulator of `scene` with the gripper moved to `start`,
/// the cord in hand.
pub fn start_backend(
    scene: Scene,
    task: &Task,
    seed: u64,
    start: Pose4,
    perception: Option<&Perception>,
) -> Result<HostContext, ProtocolError> {
    let sim = Sim::new(scene, seed)?;
    let mut backend = HostContext::new(
        Box::new(SimHardware::new(sim, task.marker_colours())),
        task,
        seed,
    );
    backend = backend.with_perception(perception);
    let pose = Pose::from_xyz_yaw(
        start.position.x,
        start.position.y,
        start.position.z,
        start.yaw,
    );
    backend
        .move_to(pose)
        .map_err(|e| ProtocolError::Start(e.to_string()))?;
    Ok(backend)
}

/// The pose `offset` (m, table axes) from the centre of clip `i`'s route start box
/// ([`StartBox`]: 5 cm beyond the clip along its slot, 10 cm above the table), fingers along
/// the slot.
pub fn route_start_at(scene: &Scene, i: usize, offset: [f64; 3]) -> Pose4 {
    let c = &scene.clips[i];
    let p = StartBox::default().point(c.x, c.y, c.yaw, offset);
    Pose4 {
        position: Vec3::new(p[0], p[1], p[2]),
        yaw: c.yaw,
    }
}

/// The centre of clip `i`'s route start box.
pub fn route_start_centre(scene: &Scene, i: usize) -> Pose4 {
    route_start_at(scene, i, [0.0; 3])
}

/// A start drawn uniformly from clip `i`'s route start box (where demonstrations start).
pub fn sample_route_start(scene: &Scene, i: usize, rng: &mut impl Rng) -> Pose4 {
    let h = StartBox::default().half_size();
    let offset = [
        rng.gen_range(-h[0]..h[0]),
        rng.gen_range(-h[1]..h[1]),
        rng.gen_range(-h[2]..h[2]),
    ];
    route_start_at(scene, i, offset)
}

/// The evaluation start: the route start box's centre within +-1 cm (+-5 mm in height).
pub fn eval_start(scene: &Scene, rng: &mut impl Rng) -> Pose4 {
    let offset = [
        rng.gen_range(-0.01..0.01),
        rng.gen_range(-0.01..0.01),
        rng.gen_range(-0.005..0.005),
    ];
    route_start_at(scene, 0, offset)
}

/// One trial's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct SingleClipTrial {
    /// Primitive evaluated.
    pub primitive: String,
    /// `easy` or `hard`.
    pub shape: String,
    /// Index of the clip position (0-4).
    pub position: usize,
    /// Trial within the position and shape.
    pub trial: u32,
    /// Seed of the trial.
    pub seed: u64,
    /// Whether the cord ended in the clip.
    pub success: bool,
    /// Ticks used.
    pub ticks: u32,
    /// The primitive's own outcome.
    pub outcome: String,
}

/// Successes per primitive and shape, as in `single_clip.csv`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SingleClipRow {
    /// Primitive.
    pub primitive: String,
    /// `easy`, `hard` or `overall`.
    pub shape: String,
    /// Successful trials.
    pub successes: u32,
    /// Trials.
    pub trials: u32,
}

/// The five clip positions of seed `seed`, drawn from the training distribution.
pub fn clip_positions(seed: u64, n: usize) -> Vec<ClipSpec> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5c1);
    (0..n)
        .map(|_| Scene::sample_single_clip_pose(&mut rng))
        .collect()
}

/// What every trial of a single-clip evaluation shares besides the seeds.
#[derive(Clone, Copy, Debug, Default)]
pub struct Conditions {
    /// How the cord is laid.
    pub cord: CordMode,
    /// The simulator's substep (s), when not the default: for convergence checks.
    pub substep: Option<f64>,
    /// How the scenes look.
    pub look: Look,
}

/// Runs every primitive on `positions` x {easy, hard} x `trials`; the same seeds (cords,
/// starts, noise) for every primitive.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    registry: &Registry,
    primitives: &[String],
    config: &toml::Table,
    perception: Option<&Perception>,
    positions: &[ClipSpec],
    trials: u32,
    seed: u64,
    conditions: Conditions,
    mut on_trial: impl FnMut(&SingleClipTrial),
) -> Result<Vec<SingleClipTrial>, ProtocolError> {
    let mut out = Vec::new();
    for name in primitives {
        let entry = registry
            .primitives
            .get(name)
            .ok_or_else(|| ProtocolError::Primitive {
                name: name.clone(),
                reason: "no loaded plugin provides it; `tether plugins` lists them".into(),
            })?;
        for (pi, clip) in positions.iter().enumerate() {
            for shape in [CordShape::Easy, CordShape::Hard] {
                for k in 0..trials {
                    let trial_seed = seed
                        .wrapping_mul(1_000_003)
                        .wrapping_add((pi as u64) * 1000 + (shape as u64) * 100 + k as u64);
                    let mut rng = ChaCha8Rng::seed_from_u64(trial_seed);
                    let lay = conditions.cord.lay(&mut rng);
                    let mut scene = Scene::single_clip_laid(clip.clone(), shape, &lay);
                    if let Some(h) = conditions.substep {
                        scene.solver.substep = h;
                    }
                    conditions.look.apply(&mut scene, trial_seed);
                    let start = eval_start(&scene, &mut rng);
                    let task = task_for(clip, config.clone())?;
                    let mut backend = start_backend(scene, &task, trial_seed, start, perception)?;
                    let cfg = config
                        .get(name)
                        .and_then(|v| v.as_table())
                        .map(|t| t.to_string())
                        .unwrap_or_default();
                    let prim = entry
                        .entry
                        .create(&cfg)
                        .map_err(|e| ProtocolError::Primitive {
                            name: name.clone(),
                            reason: format!("refused its configuration: {e}"),
                        })?;
                    let prim = std::sync::Arc::new(std::sync::Mutex::new(prim));
                    let mut calls =
                        Calls::start(deadline_of(&task)).map_err(|e| ProtocolError::Primitive {
                            name: name.clone(),
                            reason: format!("cannot start the plugin thread: {e}"),
                        })?;
                    let _span = tracing::info_span!("single_clip", primitive = %name, position = pi, ?shape, trial = k).entered();
                    let (ticks, outcome) =
                        run_primitive(&prim, name, TICKS, &mut backend, &mut calls, None);
                    backend.stop_arm();
                    let success = backend
                        .judge()
                        .is_some_and(|r| r.first().copied().unwrap_or(false));
                    let t = SingleClipTrial {
                        primitive: name.clone(),
                        shape: shape_name(shape).into(),
                        position: pi,
                        trial: k,
                        seed: trial_seed,
                        success,
                        ticks,
                        outcome: outcome.to_string(),
                    };
                    on_trial(&t);
                    out.push(t);
                }
            }
        }
    }
    Ok(out)
}

/// `easy` or `hard`.
pub fn shape_name(s: CordShape) -> &'static str {
    match s {
        CordShape::Easy => "easy",
        CordShape::Hard => "hard",
    }
}

/// Successes per primitive and shape, plus an `overall` row per primitive.
pub fn summarise(trials: &[SingleClipTrial]) -> Vec<SingleClipRow> {
    let mut rows: Vec<SingleClipRow> = Vec::new();
    let mut names: Vec<&str> = Vec::new();
    for t in trials {
        if !names.contains(&t.primitive.as_str()) {
            names.push(&t.primitive);
        }
    }
    for name in names {
        for shape in ["easy", "hard", "overall"] {
            let sel: Vec<&SingleClipTrial> = trials
                .iter()
                .filter(|t| t.primitive == name && (shape == "overall" || t.shape == shape))
                .collect();
            rows.push(SingleClipRow {
                primitive: name.to_string(),
                shape: shape.to_string(),
                successes: sel.iter().filter(|t| t.success).count() as u32,
                trials: sel.len() as u32,
            });
        }
    }
    rows
}

/// The table as the paper prints it: one row per primitive, easy / hard / overall.
pub fn table(rows: &[SingleClipRow]) -> String {
    let mut s = format!(
        "{:<18} {:>9} {:>9} {:>9}\n",
        "primitive", "easy", "hard", "overall"
    );
    let mut names: Vec<&str> = Vec::new();
    for r in rows {
        if !names.contains(&r.primitive.as_str()) {
            names.push(&r.primitive);
        }
    }
    for n in names {
        let cell = |shape: &str| {
            rows.iter()
                .find(|r| r.primitive == n && r.shape == shape)
                .map(|r| format!("{}/{}", r.successes, r.trials))
                .unwrap_or_default()
        };
        s += &format!(
            "{:<18} {:>9} {:>9} {:>9}\n",
            n,
            cell("easy"),
            cell("hard"),
            cell("overall")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_has_overall_rows() {
        let t = |p: &str, shape: &str, success| SingleClipTrial {
            primitive: p.into(),
            shape: shape.into(),
            position: 0,
            trial: 0,
            seed: 0,
            success,
            ticks: 1,
            outcome: String::new(),
        };
        let rows = summarise(&[
            t("a", "easy", true),
            t("a", "hard", false),
            t("a", "hard", true),
        ]);
        assert_eq!(rows.len(), 3);
        assert_eq!((rows[1].successes, rows[1].trials), (1, 2));
        assert_eq!((rows[2].successes, rows[2].trials), (2, 3));
        assert!(table(&rows).contains("1/1"));
    }

    #[test]
    fn laid_cords_differ_between_trials_and_replay_from_the_seed() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(CordMode::Fixed.lay(&mut rng), CordLay::default());
        let (a, b) = (CordMode::Laid.lay(&mut rng), CordMode::Laid.lay(&mut rng));
        assert_ne!(a, b);
        assert_ne!(a, CordLay::default());
        let lay = |seed| CordMode::Laid.lay(&mut ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(lay(7), lay(7));
    }

    #[test]
    fn positions_are_seeded() {
        assert_eq!(clip_positions(3, 5), clip_positions(3, 5));
        assert_ne!(clip_positions(3, 5), clip_positions(4, 5));
    }
}
