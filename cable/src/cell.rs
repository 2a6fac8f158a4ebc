//! The cable-routing work cell's part of a task file (`[[clips]]`, `[cord]`, `[cameras]`), the
//! simulator scene of an episode built from it, its `sim` backend, and sampled layouts.

use std::path::Path;

use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use tether_runtime::backend::Backend;
use tether_runtime::task::{Task, TaskError, WorkCell};
use tether_runtime::validate::{self, Checker, Key, Problem};
use tether_sim::{CameraRig, CordParams, Scene};
use tether_skill_api::ClipEstimate;

use crate::sim_backend::SimHardware;

/// Most clips a task may have.
pub const MAX_CLIPS: usize = 8;
/// Largest camera image side (pixels).
pub const MAX_IMAGE_SIDE: usize = 2048;

/// A marker colour: a name (`red`, `green`, `blue`, `yellow`) or `[r, g, b]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Colour {
    /// One of the default marker colours by name.
    Named(String),
    /// An RGB triple.
    Rgb([u8; 3]),
}

impl Colour {
    /// The RGB value, or `None` for an unknown name.
    pub fn rgb(&self) -> Option<[u8; 3]> {
        match self {
            Colour::Rgb(c) => Some(*c),
            Colour::Named(n) => match n.as_str() {
                "red" => Some(tether_sim::scene::MARKER_COLOURS[0]),
                "green" => Some(tether_sim::scene::MARKER_COLOURS[1]),
                "blue" => Some(tether_sim::scene::MARKER_COLOURS[2]),
                "yellow" => Some(tether_sim::scene::MARKER_COLOURS[3]),
                _ => None,
            },
        }
    }
}

/// A clip in a task file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ClipEntry {
    /// Slot centre x (m).
    pub x: f64,
    /// Slot centre y (m).
    pub y: f64,
    /// Slot yaw (degrees).
    pub yaw_deg: f64,
    /// Marker colour of this clip.
    pub marker: Colour,
}

/// The cord, where a task changes the defaults.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CordEntry {
    /// Fixed end on the table (m); default 22 cm left of the first clip.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub anchor: Option<[f64; 2]>,
    /// Physical parameters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<CordParams>,
}

/// The cell's tables of a task file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CellTables {
    /// Clips in routing order.
    pub clips: Vec<ClipEntry>,
    /// The cord.
    #[serde(default)]
    pub cord: CordEntry,
    /// Cameras; the default rig when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cameras: Option<CameraRig>,
    /// How episodes look.
    #[serde(default, skip_serializing_if = "AppearanceEntry::is_default")]
    pub appearance: AppearanceEntry,
    /// The simulator's settings, where a task changes the defaults.
    #[serde(default, skip_serializing_if = "SimulatorEntry::is_default")]
    pub simulator: SimulatorEntry,
}

/// The simulator's settings of a task (`[simulator]`).
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulatorEntry {
    /// The physics substep in milliseconds (default: the simulator's, chosen by the
    /// convergence measurements of docs/experiments.md); halve it to check that a result is
    /// physics.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub substep_ms: Option<f64>,
}

impl SimulatorEntry {
    fn is_default(&self) -> bool {
        self == &Self::default()
    }
}

/// Sets `task`'s simulator substep (ms), as a `[simulator]` table in the file would.
pub fn set_substep_ms(task: &mut Task, ms: f64) {
    let mut t = toml::Table::new();
    t.insert("substep_ms".into(), toml::Value::Float(ms));
    match task
        .file
        .cell
        .get_mut("simulator")
        .and_then(|v| v.as_table_mut())
    {
        Some(existing) => existing.extend(t),
        None => {
            task.file
                .cell
                .insert("simulator".into(), toml::Value::Table(t));
        }
    }
}

/// How a task's episodes look.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AppearanceEntry {
    /// Draw the light, colours, sensor noise and camera mounts anew for every episode from
    /// its seed (default true); false renders every episode with the nominal look.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub randomise: Option<bool>,
}

impl AppearanceEntry {
    fn is_default(&self) -> bool {
        self == &Self::default()
    }

    /// Whether episodes get a randomised look.
    pub fn randomised(&self) -> bool {
        self.randomise.unwrap_or(true)
    }
}

/// The cable-routing work cell of the paper.
#[derive(Debug, Clone, Copy)]
pub struct CableRouting;

/// The cell, as tasks refer to it.
pub static CABLE_ROUTING: CableRouting = CableRouting;

/// Reads and checks a cable-routing task file.
pub fn load(path: &Path) -> Result<Task, TaskError> {
    Task::load(path, &CABLE_ROUTING)
}

/// Parses cable-routing task text; `path` names it in errors.
pub fn parse(path: &Path, text: &str) -> Result<Task, TaskError> {
    Task::parse(path, text, &CABLE_ROUTING)
}

/// The task `host`'s host tables (limits, budgets, models, selector, primitives, ...) with the
/// work cell's tables (clips, cord, cameras, look) and the description of `layout_text`: the
/// same layout run under another host setup. Relative paths (models) resolve as in `host`;
/// `name` names the task.
pub fn with_layout(host: &Path, layout_text: &str, name: &str) -> Result<Task, TaskError> {
    let read = std::fs::read_to_string(host).map_err(|source| TaskError::Read {
        path: host.to_path_buf(),
        source,
    })?;
    with_layout_text(host, &read, layout_text, name)
}

/// The same with the host tables given as text (`host` names them in errors and anchors
/// relative paths).
pub fn with_layout_text(
    host: &Path,
    host_text: &str,
    layout_text: &str,
    name: &str,
) -> Result<Task, TaskError> {
    let read = host_text;
    let parse = |text: &str| -> Result<toml::Table, TaskError> {
        toml::from_str(text).map_err(|e| TaskError::Parse {
            path: host.to_path_buf(),
            line: 1,
            column: 1,
            message: e.to_string(),
        })
    };
    let host_keys = tether_runtime::task::host_keys();
    let is_layout = |k: &str| k == "description" || !host_keys.iter().any(|h| h == k);
    let mut table = parse(read)?;
    table.retain(|k, _| !is_layout(k));
    for (k, v) in parse(layout_text)? {
        if is_layout(&k) {
            table.insert(k, v);
        }
    }
    let text = toml::to_string(&table).map_err(|e| TaskError::Invalid {
        path: host.to_path_buf(),
        at: None,
        message: e.to_string(),
    })?;
    let mut task = parse_task(host, &text)?;
    task.name = name.to_string();
    Ok(task)
}

fn parse_task(path: &Path, text: &str) -> Result<Task, TaskError> {
    Task::parse(path, text, &CABLE_ROUTING)
}

/// The cell's tables of `task`, read and checked.
pub fn tables(task: &Task) -> Result<CellTables, TaskError> {
    read_tables(&task.file.cell).map_err(|p| {
        let first = p.first().map(|p| (p.key(), p.message.clone()));
        let (key, message) = first.unwrap_or_default();
        task.invalid_at(&[&key], &format!("{key}: {message}"))
    })
}

fn read_tables(cell: &toml::Table) -> Result<CellTables, Vec<Problem>> {
    let one = |p: Problem| vec![p];
    let clips: Vec<ClipEntry> = validate::table(cell, "clips")
        .map_err(one)?
        .unwrap_or_default();
    let t = CellTables {
        cord: validate::table(cell, "cord")
            .map_err(one)?
            .unwrap_or_default(),
        cameras: validate::table(cell, "cameras").map_err(one)?,
        appearance: validate::table(cell, "appearance")
            .map_err(one)?
            .unwrap_or_default(),
        simulator: validate::table(cell, "simulator")
            .map_err(one)?
            .unwrap_or_default(),
        clips,
    };
    let problems = check(&t);
    if problems.is_empty() {
        Ok(t)
    } else {
        Err(problems)
    }
}

/// Every problem of the cell's tables, in file order.
fn check(t: &CellTables) -> Vec<Problem> {
    let mut c = Checker::default();
    c.name("clips", |c| {
        if t.clips.is_empty() {
            c.fail("no clips: add at least one [[clips]] table".into());
        }
        if t.clips.len() > MAX_CLIPS {
            c.fail(format!("{} clips; at most {MAX_CLIPS}", t.clips.len()));
        }
        for (i, clip) in t.clips.iter().enumerate() {
            c.at(Key::Index(i), |c| {
                c.num("x", clip.x, -1.0..=1.0, "m");
                c.num("y", clip.y, -1.0..=1.0, "m");
                c.num("yaw_deg", clip.yaw_deg, -360.0..=360.0, "degrees");
                if let (Colour::Named(n), None) = (&clip.marker, clip.marker.rgb()) {
                    c.name("marker", |c| {
                        c.fail(format!(
                            "{n:?} is not a marker colour: use red, green, blue, yellow or [r, g, b]"
                        ))
                    });
                }
            })
        }
    });
    c.name("cord", |c| {
        if let Some([x, y]) = t.cord.anchor {
            c.name("anchor", |c| {
                c.num_at(0, x, -1.0..=1.0, "m");
                c.num_at(1, y, -1.0..=1.0, "m");
            })
        }
        if let Some(p) = &t.cord.params {
            c.name("params", |c| {
                c.num("length", p.length, 0.2..=3.0, "m");
                c.num("diameter", p.diameter, 0.001..=0.02, "m");
                c.int("segments", p.segments as u64, 4..=400);
                c.positive("linear_density", p.linear_density, 1.0, "kg/m");
                c.num("bending_stiffness", p.bending_stiffness, 0.0..=1.0, "N m^2");
                c.num("damping", p.damping, 0.0..=100.0, "1/s");
                c.num("friction_static", p.friction_static, 0.0..=2.0, "");
                c.num("friction_kinetic", p.friction_kinetic, 0.0..=2.0, "");
                c.num("marker_length", p.marker_length, 0.0..=0.2, "m");
            })
        }
    });
    if let Some(ms) = t.simulator.substep_ms {
        c.name("simulator", |c| c.num("substep_ms", ms, 0.001..=1.0, "ms"));
    }
    if let Some(rig) = &t.cameras {
        c.name("cameras", |c| {
            for (name, cam) in [
                ("wrist45", &rig.wrist45),
                ("wrist225", &rig.wrist225),
                ("top", &rig.top),
                ("side", &rig.side),
            ] {
                c.name(name, |c| {
                    c.vec3("eye", cam.eye, [-3.0; 3], [3.0; 3], "m");
                    c.vec3("target", cam.target, [-3.0; 3], [3.0; 3], "m");
                    c.num("fov_deg", cam.fov_deg, 1.0..=170.0, "degrees");
                    c.int("width", cam.width as u64, 8..=MAX_IMAGE_SIDE as u64);
                    c.int("height", cam.height as u64, 8..=MAX_IMAGE_SIDE as u64);
                    c.int("supersample", cam.supersample as u64, 1..=4);
                })
            }
        })
    }
    c.into_problems()
}

impl WorkCell for CableRouting {
    fn name(&self) -> &'static str {
        "cable_routing"
    }

    fn tables(&self) -> &'static [&'static str] {
        &["clips", "cord", "cameras", "appearance", "simulator"]
    }

    fn read(&self, task: &Task) -> Result<Vec<ClipEstimate>, Vec<Problem>> {
        if task.file.backend.settings.contains_key(tether_franka::NAME) {
            tether_franka::settings(task)?;
        }
        let t = read_tables(&task.file.cell)?;
        Ok(t.clips
            .iter()
            .map(|c| ClipEstimate {
                position: [c.x, c.y, 0.0],
                yaw: c.yaw_deg.to_radians(),
                marker: c.marker.rgb().unwrap_or([255; 3]),
            })
            .collect())
    }

    fn schema(&self) -> serde_json::Value {
        serde_json::to_value(schemars::schema_for!(CellTables)).unwrap_or_default()
    }

    fn advance_on(&self) -> Vec<String> {
        // The primitive that releases the cord and moves on to the next clip.
        vec!["go_next".into()]
    }

    fn backends(&self) -> &'static [&'static str] {
        &["sim", tether_franka::NAME]
    }

    fn backend_schemas(&self) -> Vec<(&'static str, serde_json::Value)> {
        vec![(
            tether_franka::NAME,
            serde_json::to_value(schemars::schema_for!(tether_franka::config::FrankaConfig))
                .unwrap_or_default(),
        )]
    }

    fn open_backend(
        &self,
        name: &str,
        task: &Task,
        seed: u64,
    ) -> Option<Result<Box<dyn Backend>, String>> {
        match name {
            "sim" => Some(sim_hardware(task, seed).map(|b| Box::new(b) as Box<dyn Backend>)),
            tether_franka::NAME => Some(tether_franka::open(task)),
            _ => None,
        }
    }
}

/// The simulator backend of one episode of `task` from `seed` (its [`scene`], settled).
pub fn sim_hardware(task: &Task, seed: u64) -> Result<SimHardware, String> {
    let scene = scene(task, seed).map_err(|e| e.to_string())?;
    let sim = tether_sim::Sim::new(scene, seed).map_err(|e| e.to_string())?;
    Ok(SimHardware::new(sim, task.marker_colours()))
}

/// The simulator scene for one episode of `task`: its clips, the cord laid flat from `seed`,
/// the look its `[appearance]` table asks for.
pub fn scene(task: &Task, seed: u64) -> Result<Scene, TaskError> {
    let look = if tables(task)?.appearance.randomised() {
        crate::single_clip::Look::Randomised
    } else {
        crate::single_clip::Look::Nominal
    };
    scene_with_look(task, seed, look)
}

/// The same scene with the look `look`, whatever the task's `[appearance]` table says (for
/// collections, whose look is an option of their own).
pub fn scene_with_look(
    task: &Task,
    seed: u64,
    look: crate::single_clip::Look,
) -> Result<Scene, TaskError> {
    let t = tables(task)?;
    let clips = t
        .clips
        .iter()
        .map(|c| tether_sim::ClipSpec {
            x: c.x,
            y: c.y,
            yaw: c.yaw_deg.to_radians(),
        })
        .collect();
    let mut scene = Scene::new(clips, Vec::new());
    if let Some(p) = &t.cord.params {
        scene.cord.params = p.clone();
    }
    if let Some(rig) = &t.cameras {
        scene.cameras = rig.clone();
    }
    let anchor = t.cord.anchor.unwrap_or_else(|| scene.default_anchor());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5ce4e);
    let invalid = |message: String| TaskError::Invalid {
        path: task.path.clone(),
        at: None,
        message,
    };
    scene
        .lay_cord_flat(anchor, &mut rng)
        .map_err(|e| invalid(e.to_string()))?;
    for (m, c) in scene.cord.markers.iter_mut().zip(&t.clips) {
        m.colour = c.marker.rgb().unwrap_or(m.colour);
    }
    look.apply(&mut scene, seed);
    if let Some(ms) = t.simulator.substep_ms {
        scene.solver.substep = ms * 1e-3;
    }
    scene.validate().map_err(|e| invalid(e.to_string()))?;
    Ok(scene)
}

/// Task-file text of `n` clips sampled from the paper's distribution (regions 12.5 x 15 cm,
/// 7.5 cm apart, yaw 0-45 degrees), or out of distribution (yaw 55-85 degrees) when `ood` is
/// set, with the host's defaults and the state machine.
pub fn sample_task(n: usize, seed: u64, ood: bool) -> Result<String, toml::ser::Error> {
    use rand::Rng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let scene = Scene::sample_layout(n, &mut rng);
    let names = ["red", "green", "blue", "yellow"];
    let clips = scene
        .clips
        .iter()
        .enumerate()
        .map(|(i, c)| ClipEntry {
            x: (c.x * 1e3).round() / 1e3,
            y: (c.y * 1e3).round() / 1e3,
            yaw_deg: if ood {
                rng.gen_range(55.0f64..85.0).round()
            } else {
                c.yaw.to_degrees().round()
            },
            marker: Colour::Named(names[i % names.len()].to_string()),
        })
        .collect();
    let description = format!(
        "{n} clip(s), {} layout sampled with `tether sample-task --clips {n} --seed {seed}{}`",
        if ood {
            "out-of-distribution"
        } else {
            "in-distribution"
        },
        if ood { " --ood" } else { "" }
    );
    let cell = CellTables {
        clips,
        cord: CordEntry::default(),
        cameras: None,
        appearance: AppearanceEntry::default(),
        simulator: SimulatorEntry::default(),
    };
    // Description and clips first, as in the shipped files; then the host's defaults.
    let head = toml::to_string(&toml::Table::from_iter([(
        "description".to_string(),
        toml::Value::String(description),
    )]))?;
    let host = tether_runtime::task::TaskFile::with_selector("state_machine");
    Ok(format!(
        "{head}\n{}\n{}",
        toml::to_string(&cell)?,
        toml::to_string(&host)?
    ))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rand::{Rng, SeedableRng};
    use tether_runtime::backend::Backend;
    use tether_runtime::backends::open;
    use tether_runtime::task::{Task, TaskError};

    use super::*;

    /// `tether eval --substep-ms` and a `[simulator]` table give the episode's simulation
    /// that substep, and a bad one is refused naming the key.
    #[test]
    fn the_substep_of_a_task_reaches_its_simulation() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks");
        let mut t = load(&dir.join("one_clip_a.toml")).expect("task");
        let default = scene(&t, 3).expect("scene").solver.substep;
        set_substep_ms(&mut t, default * 1e3 / 2.0);
        let halved = scene(&t, 3).expect("scene");
        assert_eq!(halved.solver.substep, default / 2.0);
        let sim = tether_sim::Sim::new(halved, 3).expect("sim");
        assert_eq!(sim.substep(), default / 2.0);
        set_substep_ms(&mut t, 5.0);
        let e = tables(&t).expect_err("5 ms is refused").to_string();
        assert!(e.contains("simulator.substep_ms"), "{e}");
    }

    #[test]
    fn a_layout_runs_under_another_tasks_host_tables() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks");
        let layout = load(&dir.join("one_clip_b.toml")).expect("layout");
        let host = load(&dir.join("three_clips_a.toml")).expect("host");
        let t = with_layout(&dir.join("three_clips_a.toml"), &layout.text, &layout.name)
            .expect("combined");
        assert_eq!(t.name, "one_clip_b");
        assert_eq!(t.file.description, layout.file.description);
        assert_eq!(tables(&t).expect("cell").clips.len(), 1);
        assert_eq!(t.targets, layout.targets, "the layout's clips");
        assert_eq!(
            t.file.selector, host.file.selector,
            "the host's selector table"
        );
        assert_eq!(t.file.primitives, host.file.primitives);
        assert_eq!(
            t.models_dir(),
            host.models_dir(),
            "models resolve as in the host file"
        );
        assert_eq!(t.file.limits, host.file.limits);
    }

    fn shipped() -> Vec<(String, String)> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks");
        let mut v: Vec<(String, String)> = std::fs::read_dir(&dir)
            .expect("configs/tasks")
            .map(|e| {
                let p = e.expect("entry").path();
                let text = std::fs::read_to_string(&p).expect("read");
                (p.display().to_string(), text)
            })
            .collect();
        v.sort();
        v
    }

    fn one_clip() -> Task {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks/one_clip_a.toml");
        load(&p).expect("shipped task")
    }

    const GOOD: &str = r#"
description = "one clip"
[[clips]]
x = 0.0
y = 0.0
yaw_deg = 10.0
marker = "red"
[selector]
name = "state_machine"
"#;

    fn check(text: &str) -> Result<Task, TaskError> {
        parse(Path::new("configs/tasks/t.toml"), text)
    }

    #[test]
    fn shipped_tasks_load() {
        let mut n = 0;
        for (p, text) in shipped() {
            let t = parse(Path::new(&p), &text).unwrap_or_else(|e| panic!("{e}"));
            scene(&t, 0).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
        assert_eq!(
            n, 16,
            "4 x 1, 2, 3 clips, 3 out of distribution, one with 4 clips"
        );
    }

    #[test]
    fn good_task_parses_with_the_cells_defaults() {
        let t = check(GOOD).expect("valid");
        assert_eq!(t.backend_name(), "sim");
        assert_eq!(t.advance_on(), vec!["go_next".to_string()]);
        let scene = scene(&t, 1).expect("scene");
        assert_eq!(scene.clips.len(), 1);
        assert_eq!(
            scene.cord.markers[0].colour,
            tether_sim::scene::MARKER_COLOURS[0]
        );
        assert_eq!(
            t.marker_colours(),
            vec![tether_sim::scene::MARKER_COLOURS[0]]
        );
    }

    #[test]
    fn cell_errors_name_file_line_column_and_key() {
        let cases = [
            (
                GOOD.replace("yaw_deg = 10.0", "yaw_deg = 10.0\nyaw = 3"),
                "clips[0].yaw: unknown field `yaw`",
                7,
            ),
            (
                GOOD.replace("x = 0.0", "x = \"left\""),
                "clips[0].x: invalid type",
                4,
            ),
            (GOOD.replace("\"red\"", "\"mauve\""), "clips[0].marker", 7),
            (
                GOOD.replace("x = 0.0", "x = 1e16"),
                "clips[0].x: 10000000000000000 is outside",
                4,
            ),
            (
                GOOD.replace("[selector]", "[cord]\nanchor = [0.1, nan]\n[selector]"),
                "cord.anchor[1]: NaN is outside",
                9,
            ),
        ];
        for (text, needle, line) in cases {
            let e = check(&text).expect_err("must fail").to_string();
            assert!(
                e.starts_with(&format!("configs/tasks/t.toml:{line}:")),
                "{e}"
            );
            assert!(e.contains(needle), "{e}");
        }
        let e = check("[selector]\nname = \"s\"\n")
            .expect_err("no clips")
            .to_string();
        assert!(e.contains("no clips"), "{e}");
    }

    #[test]
    fn sampled_tasks_load_back() {
        for (n, ood) in [(1, false), (3, false), (2, true)] {
            let text = sample_task(n, 5, ood).expect("serialises");
            let t =
                parse(Path::new("sampled.toml"), &text).unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(t.targets.len(), n);
            scene(&t, 0).expect("scene");
        }
    }

    #[test]
    fn a_camera_too_large_to_allocate_is_refused() {
        let mut t = one_clip();
        let mut rig = CameraRig::default();
        rig.top.width = 4_294_967_296;
        let mut tables = tables(&t).expect("tables");
        tables.cameras = Some(rig);
        t.file.cell = toml::Table::try_from(&tables).expect("table");
        let problems = read_tables(&t.file.cell).expect_err("refused");
        assert!(
            problems.iter().any(|p| p.key() == "cameras.top.width"),
            "{problems:?}"
        );
    }

    fn sim() -> Box<dyn Backend> {
        open("sim", &one_clip(), 3).expect("sim backend")
    }

    tether_runtime::backend_conformance!(simulator, sim, one_clip());

    /// Mutated shipped task files never panic, hang or allocate without bound in parsing,
    /// validation and scene building: they load or are refused with an error.
    #[test]
    fn mutated_task_files_never_crash_the_host() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let files = shipped();
        let evil = [
            "1e16",
            "-1e16",
            "nan",
            "inf",
            "-inf",
            "4294967296",
            "18446744073709551615",
            "-1",
            "0",
            "1e-300",
            "\"x\"",
            "[]",
            "{}",
            "true",
            "9999999",
            "-0.0",
        ];
        let started = std::time::Instant::now();
        let (mut loaded, mut refused) = (0, 0);
        for case in 0..400 {
            let (_, text) = &files[case % files.len()];
            let mut t = text.clone();
            for _ in 0..rng.gen_range(1..4) {
                match rng.gen_range(0..4) {
                    // Replace a number with an extreme value.
                    0 | 1 => {
                        let spans: Vec<(usize, usize)> = number_spans(&t);
                        if let Some(&(a, b)) = spans.get(rng.gen_range(0..spans.len().max(1))) {
                            let v = evil[rng.gen_range(0..evil.len())];
                            t.replace_range(a..b, v);
                        }
                    }
                    // Drop or duplicate a line.
                    2 => {
                        let mut lines: Vec<&str> = t.lines().collect();
                        if !lines.is_empty() {
                            let i = rng.gen_range(0..lines.len());
                            if rng.gen_bool(0.5) {
                                lines.remove(i);
                            } else {
                                lines.insert(i, lines[i]);
                            }
                        }
                        t = lines.join("\n");
                    }
                    // Truncate.
                    _ => {
                        let n = rng.gen_range(0..=t.len());
                        let n = (0..=n).rev().find(|&k| t.is_char_boundary(k)).unwrap_or(0);
                        t.truncate(n);
                    }
                }
            }
            let one = std::time::Instant::now();
            match parse(Path::new("fuzz.toml"), &t)
                .and_then(|task| scene(&task, 0).map(|s| (task, s)))
            {
                Ok((_, scene)) => {
                    tether_sim::Sim::new(scene, 0).map(|_| ()).unwrap_or(());
                    loaded += 1;
                }
                Err(e) => {
                    assert!(e.to_string().starts_with("fuzz.toml"), "{e}");
                    refused += 1;
                }
            }
            assert!(
                one.elapsed().as_secs() < 5,
                "case {case} took {:?}:\n{t}",
                one.elapsed()
            );
        }
        assert!(
            loaded > 20 && refused > 100,
            "loaded {loaded}, refused {refused}"
        );
        assert!(started.elapsed().as_secs() < 120);
    }

    /// Byte ranges of the numbers after `=` or inside arrays in a TOML text.
    fn number_spans(t: &str) -> Vec<(usize, usize)> {
        let b = t.as_bytes();
        let mut out = Vec::new();
        let mut i = 0;
        while i < b.len() {
            let c = b[i];
            let starts = (c.is_ascii_digit() || c == b'-')
                && i > 0
                && matches!(b[i - 1], b' ' | b'[' | b',');
            if starts {
                let j = (i..b.len())
                    .find(|&k| !(b[k].is_ascii_alphanumeric() || b"-+._".contains(&b[k])))
                    .unwrap_or(b.len());
                out.push((i, j));
                i = j;
            } else {
                i += 1;
            }
        }
        out
    }
}
