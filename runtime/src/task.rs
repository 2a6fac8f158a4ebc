//! Task files: one TOML file per clip layout (`configs/tasks/*.toml`), mapped onto a simulator
//! scene and the scheduler's limits.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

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

/// The workspace box the TCP must stay in (m, base frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Default for Workspace {
    fn default() -> Self {
        Self {
            min: [-0.6, -0.45, 0.0],
            max: [0.6, 0.4, 0.45],
        }
    }
}

/// Speed limits the host enforces on every command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest commanded linear speed (m/s).
    pub max_speed: f64,
    /// Largest commanded yaw rate (rad/s).
    pub max_yaw_rate: f64,
    /// A command faster than this many times the limit is rejected as out of range, not clamped.
    pub reject_factor: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_speed: 0.25,
            max_yaw_rate: 1.0,
            reject_factor: 10.0,
        }
    }
}

/// How long an episode may run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Budgets {
    /// Most primitives run for one clip.
    pub primitives_per_clip: u32,
    /// Most primitives in one episode.
    pub primitives_per_episode: u32,
    /// Most control ticks of one primitive.
    pub ticks_per_primitive: u32,
    /// Most direct actions (`Decision::Act`, one control period each) in one episode; they do
    /// not count as primitives.
    pub actions_per_episode: u32,
}

impl Default for Budgets {
    fn default() -> Self {
        Self {
            primitives_per_clip: 10,
            primitives_per_episode: 30,
            ticks_per_primitive: 100,
            actions_per_episode: 3000,
        }
    }
}

/// The error of the clip estimates handed to primitives, as a detector would make.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Estimation {
    /// Standard deviation of each position coordinate (m).
    pub position_sigma: f64,
    /// Standard deviation of the yaw (degrees).
    pub yaw_sigma_deg: f64,
}

impl Default for Estimation {
    fn default() -> Self {
        Self {
            position_sigma: 0.003,
            yaw_sigma_deg: 3.0,
        }
    }
}

/// The watchdog over plugin calls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Watchdog {
    /// Longest one plugin call (a tick, a decision, a constructor) may take of its own time,
    /// not counting the host's work for it (s). Past it the arm is stopped and the episode
    /// fails as `plugin_timeout`.
    pub deadline: f64,
}

impl Default for Watchdog {
    fn default() -> Self {
        // Five control periods: a learned tick takes milliseconds, a scripted one less.
        Self { deadline: 1.0 }
    }
}

/// How the episode moves through its stages (clips).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Stages {
    /// Primitives whose run advances to the next stage (and clears the history); after the
    /// last stage the episode ends.
    pub advance_on: Vec<String>,
}

impl Default for Stages {
    fn default() -> Self {
        // The cable-routing cell's primitive that moves to the next clip.
        Self {
            advance_on: vec!["go_next".into()],
        }
    }
}

/// Which hardware backend runs the task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BackendEntry {
    /// Backend name (`sim`, `null`); `--backend` overrides it.
    pub name: String,
}

impl Default for BackendEntry {
    fn default() -> Self {
        Self { name: "sim".into() }
    }
}

/// Which selector runs, with its configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SelectorEntry {
    /// Registered selector name.
    pub name: String,
    /// The table handed to the selector's constructor.
    #[serde(default)]
    #[schemars(with = "std::collections::BTreeMap<String, serde_json::Value>")]
    pub config: toml::Table,
}

/// The cord, where a task changes the defaults.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CordEntry {
    /// Fixed end on the table (m); default 22 cm left of the first clip.
    pub anchor: Option<[f64; 2]>,
    /// Physical parameters.
    pub params: Option<tether_sim::CordParams>,
}

/// A task file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TaskFile {
    /// One line about the layout.
    #[serde(default)]
    pub description: String,
    /// Clips in routing order.
    pub clips: Vec<ClipEntry>,
    /// The cord.
    #[serde(default)]
    pub cord: CordEntry,
    /// Cameras; the default rig when absent.
    pub cameras: Option<tether_sim::CameraRig>,
    /// The TCP's box.
    #[serde(default)]
    pub workspace: Workspace,
    /// Command limits.
    #[serde(default)]
    pub limits: Limits,
    /// Episode budgets.
    #[serde(default)]
    pub budgets: Budgets,
    /// Clip estimation error.
    #[serde(default)]
    pub estimation: Estimation,
    /// The watchdog over plugin calls.
    #[serde(default)]
    pub watchdog: Watchdog,
    /// How stages advance.
    #[serde(default)]
    pub stages: Stages,
    /// The hardware backend.
    #[serde(default)]
    pub backend: BackendEntry,
    /// The default selector.
    pub selector: SelectorEntry,
    /// Directory of the models (ONNX + manifests) the task's learned skills use, relative to
    /// the task file.
    #[serde(default)]
    pub models: Option<String>,
    /// Per-primitive configuration tables, by primitive name.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, BTreeMap<String, serde_json::Value>>")]
    pub primitives: BTreeMap<String, toml::Table>,
}

/// A task file that failed to load.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or does not match the format.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, naming the key.
        message: String,
    },
    /// Well-formed but not a task the system can run.
    #[error("{}{}: {message}", path.display(), at.map_or(String::new(), |(l, c)| format!(":{l}:{c}")))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line and column of the offending value, when it is written in the file.
        at: Option<(usize, usize)>,
        /// What is wrong and how to fix it.
        message: String,
    },
}

/// A task loaded from a file.
#[derive(Clone, Debug)]
pub struct Task {
    /// The file's stem.
    pub name: String,
    /// The file.
    pub path: PathBuf,
    /// Its content.
    pub file: TaskFile,
    /// Its text, for pointing at the line of a value (empty for built-in tasks).
    pub text: String,
}

impl Task {
    /// Reads and checks a task file.
    pub fn load(path: &Path) -> Result<Self, TaskError> {
        let text = std::fs::read_to_string(path).map_err(|source| TaskError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses task text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, TaskError> {
        let file: TaskFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            TaskError::Parse {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        let invalid = |message: String| TaskError::Invalid {
            path: path.to_path_buf(),
            at: None,
            message,
        };
        if file.clips.is_empty() {
            return Err(invalid("no clips: add at least one [[clips]] table".into()));
        }
        for (i, c) in file.clips.iter().enumerate() {
            if c.marker.rgb().is_none() {
                let at = crate::validate::locate(
                    text,
                    &[
                        crate::validate::Key::Name("clips".into()),
                        crate::validate::Key::Index(i),
                        crate::validate::Key::Name("marker".into()),
                    ],
                )
                .map(|o| line_col(text, o));
                return Err(TaskError::Invalid {
                    path: path.to_path_buf(),
                    at,
                    message: format!(
                        "clips[{i}].marker {:?}: use red, green, blue, yellow or [r, g, b]",
                        c.marker
                    ),
                });
            }
        }
        let problems = crate::validate::check(&file);
        if let Some(first) = problems.first() {
            let at = crate::validate::locate(text, &first.path).map(|o| line_col(text, o));
            let mut message = format!("{}: {}", first.key(), first.message);
            for p in &problems[1..] {
                let place = crate::validate::locate(text, &p.path)
                    .map(|o| line_col(text, o))
                    .map_or(String::new(), |(l, c)| format!(" (line {l}, column {c})"));
                message += &format!("\n  also {}: {}{place}", p.key(), p.message);
            }
            return Err(TaskError::Invalid {
                path: path.to_path_buf(),
                at,
                message,
            });
        }
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("task")
            .to_string();
        Ok(Self {
            name,
            path: path.to_path_buf(),
            file,
            text: text.to_string(),
        })
    }

    /// The marker colour of each clip, in routing order (validated, so every name is known).
    pub fn marker_colours(&self) -> Vec<[u8; 3]> {
        self.file
            .clips
            .iter()
            .map(|c| c.marker.rgb().unwrap_or([255; 3]))
            .collect()
    }

    /// `file:line:column: message` for a problem with the value at `keys` (dotted table keys
    /// with `[i]` indices, e.g. `primitives.pickup` then `grasp.height`), or `file: message`
    /// when the value is not written in the file.
    pub fn error_at(&self, keys: &[&str], message: &str) -> String {
        let path = crate::validate::parse_keys(keys);
        match crate::validate::locate(&self.text, &path) {
            Some(o) => {
                let (l, c) = line_col(&self.text, o);
                format!("{}:{l}:{c}: {message}", self.path.display())
            }
            None => format!("{}: {message}", self.path.display()),
        }
    }

    /// The task's models directory, resolved against the task file's directory.
    pub fn models_dir(&self) -> Option<PathBuf> {
        let m = self.file.models.as_ref()?;
        let base = self.path.parent().unwrap_or(Path::new("."));
        Some(base.join(m))
    }

    /// The simulator scene for one episode: the task's clips, the cord laid flat from `seed`.
    pub fn scene(&self, seed: u64) -> Result<tether_sim::Scene, TaskError> {
        use rand::SeedableRng;
        let clips = self
            .file
            .clips
            .iter()
            .map(|c| tether_sim::ClipSpec {
                x: c.x,
                y: c.y,
                yaw: c.yaw_deg.to_radians(),
            })
            .collect();
        let mut scene = tether_sim::Scene::new(clips, Vec::new());
        if let Some(p) = &self.file.cord.params {
            scene.cord.params = p.clone();
        }
        if let Some(rig) = &self.file.cameras {
            scene.cameras = rig.clone();
        }
        let anchor = self
            .file
            .cord
            .anchor
            .unwrap_or_else(|| scene.default_anchor());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5ce4e);
        scene
            .lay_cord_flat(anchor, &mut rng)
            .map_err(|e| TaskError::Invalid {
                path: self.path.clone(),
                at: None,
                message: e.to_string(),
            })?;
        for (m, c) in scene.cord.markers.iter_mut().zip(&self.file.clips) {
            m.colour = c.marker.rgb().unwrap_or(m.colour);
        }
        scene.validate().map_err(|e| TaskError::Invalid {
            path: self.path.clone(),
            at: None,
            message: e.to_string(),
        })?;
        Ok(scene)
    }
}

/// The JSON schema of task files (editors validate TOML against it, e.g. with taplo).
pub fn schema_json() -> String {
    let schema = schemars::schema_for!(TaskFile);
    serde_json::to_string_pretty(&schema).unwrap_or_default() + "\n"
}

/// The JSON schema of task files with every loaded plugin's configuration table: each
/// primitive's under `primitives.NAME`, the selectors' under `selector.config` (any of them).
pub fn schema_json_with(registry: &crate::registry::Registry) -> String {
    use serde_json::{json, Map, Value};
    let mut root = match serde_json::to_value(schemars::schema_for!(TaskFile)) {
        Ok(v) => v,
        Err(_) => return schema_json(),
    };
    let mut defs: Map<String, Value> = root
        .get("definitions")
        .and_then(|d| d.as_object().cloned())
        .unwrap_or_default();
    // A plugin schema's own definitions join the root's; its refs already point there.
    let mut adopt = |schema: &str| -> Value {
        let mut v: Value = serde_json::from_str(schema).unwrap_or(json!({}));
        if let Some(d) = v.as_object_mut().and_then(|o| o.remove("definitions")) {
            if let Some(d) = d.as_object() {
                for (k, s) in d {
                    defs.entry(k.clone()).or_insert_with(|| s.clone());
                }
            }
        }
        if let Some(o) = v.as_object_mut() {
            o.remove("$schema");
        }
        v
    };
    let prims: Map<String, Value> = registry
        .primitives
        .iter()
        .map(|(name, p)| (name.clone(), adopt(&p.entry.config_schema())))
        .collect();
    let sels: Vec<Value> = registry
        .selectors
        .values()
        .map(|s| adopt(&s.entry.config_schema()))
        .collect();
    if let Some(p) = root.pointer_mut("/properties/primitives") {
        p["properties"] = Value::Object(prims);
    }
    if !sels.is_empty() {
        if let Some(d) = defs.get_mut("SelectorEntry") {
            d["properties"]["config"] = json!({ "anyOf": sels });
        }
    }
    root["definitions"] = Value::Object(defs);
    serde_json::to_string_pretty(&root).unwrap_or_default() + "\n"
}

/// Samples a task file: `n` clips from the paper's distribution (regions 12.5 x 15 cm, 7.5 cm
/// apart, yaw 0-45 degrees), or out of distribution (yaw 55-85 degrees) when `ood` is set.
pub fn sample_task(n: usize, seed: u64, ood: bool) -> TaskFile {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let scene = tether_sim::Scene::sample_layout(n, &mut rng);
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
    TaskFile {
        description: format!(
            "{n} clip(s), {} layout sampled with `tether sample-task --clips {n} --seed {seed}{}`",
            if ood {
                "out-of-distribution"
            } else {
                "in-distribution"
            },
            if ood { " --ood" } else { "" }
        ),
        clips,
        cord: CordEntry::default(),
        cameras: None,
        workspace: Workspace::default(),
        limits: Limits::default(),
        budgets: Budgets::default(),
        estimation: Estimation::default(),
        watchdog: Watchdog::default(),
        stages: Stages::default(),
        backend: BackendEntry::default(),
        selector: SelectorEntry {
            name: "state_machine".into(),
            config: toml::Table::new(),
        },
        models: None,
        primitives: BTreeMap::new(),
    }
}

/// 1-based line and column of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        Task::parse(Path::new("configs/tasks/t.toml"), text)
    }

    #[test]
    fn shipped_tasks_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tasks");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).expect("configs/tasks") {
            let p = e.expect("entry").path();
            let t = Task::load(&p).unwrap_or_else(|e| panic!("{e}"));
            t.scene(0).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
        assert_eq!(
            n, 16,
            "4 x 1, 2, 3 clips, 3 out of distribution, one with 4 clips"
        );
    }

    #[test]
    fn good_task_parses_with_defaults() {
        let t = check(GOOD).expect("valid");
        assert_eq!(t.name, "t");
        assert_eq!(t.file.budgets, Budgets::default());
        let scene = t.scene(1).expect("scene");
        assert_eq!(scene.clips.len(), 1);
        assert_eq!(
            scene.cord.markers[0].colour,
            tether_sim::scene::MARKER_COLOURS[0]
        );
    }

    #[test]
    fn errors_name_file_line_column_and_key() {
        let cases = [
            (
                GOOD.replace("yaw_deg = 10.0", "yaw_deg = 10.0\nyaw = 3"),
                "unknown field `yaw`",
                7,
            ),
            (GOOD.replace("x = 0.0", "x = \"left\""), "invalid type", 4),
            (
                GOOD.replace("[selector]", "[selector"),
                "invalid table header",
                8,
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
        let e = check(&GOOD.replace("\"red\"", "\"mauve\""))
            .expect_err("bad colour")
            .to_string();
        assert!(e.contains("clips[0].marker") && e.contains("mauve"), "{e}");
    }
}
