//! Task files (`configs/tasks/*.toml`): the host's tables (safety limits, budgets, watchdog,
//! stages, backend, selector and other selectors' tables, models, primitive tables) and the
//! work cell's, which a [`WorkCell`] reads (the clips, cord and cameras of cable routing are
//! `tether-cable`'s).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tether_skill_api::ClipEstimate;

use crate::backend::Backend;
use crate::validate::{Key, Problem};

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
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Stages {
    /// Primitives whose run advances to the next stage (and clears the history); after the
    /// last stage the episode ends. Default: the work cell's (`go_next` for cable routing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub advance_on: Option<Vec<String>>,
}

/// Which hardware backend runs the task, and the backends' own settings.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct BackendEntry {
    /// Backend name (`null`, or one of the work cell's: `sim` and `franka` for cable
    /// routing); default the cell's first; `--backend` overrides it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Settings tables by backend name (`[backend.franka] url = "http://HOST:5000"`), read
    /// by that backend when it opens; any other key is an error.
    #[serde(flatten, skip_serializing_if = "toml::Table::is_empty")]
    #[schemars(with = "BTreeMap<String, BTreeMap<String, serde_json::Value>>")]
    pub settings: toml::Table,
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

/// A task file: the host's tables, and the work cell's as they are written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TaskFile {
    /// One line about the layout.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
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
    /// Configuration tables of other selectors, by name (`[selectors.learned]`): used where
    /// `tether eval --selectors` or `--selector` names one instead of the default.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[schemars(with = "BTreeMap<String, BTreeMap<String, serde_json::Value>>")]
    pub selectors: BTreeMap<String, toml::Table>,
    /// Directory of the models (ONNX + manifests) the task's learned skills use, relative to
    /// the task file.
    #[serde(default)]
    pub models: Option<String>,
    /// Per-primitive configuration tables, by primitive name.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, BTreeMap<String, serde_json::Value>>")]
    pub primitives: BTreeMap<String, toml::Table>,
    /// The work cell's own tables (clips, cord, cameras for cable routing), read by the cell.
    #[serde(flatten)]
    #[schemars(skip)]
    pub cell: toml::Table,
}

impl TaskFile {
    /// A task file with the host's defaults, running `selector`, and no cell tables yet.
    pub fn with_selector(selector: &str) -> Self {
        Self {
            description: String::new(),
            workspace: Workspace::default(),
            limits: Limits::default(),
            budgets: Budgets::default(),
            estimation: Estimation::default(),
            watchdog: Watchdog::default(),
            stages: Stages::default(),
            backend: BackendEntry::default(),
            selector: SelectorEntry {
                name: selector.into(),
                config: toml::Table::new(),
            },
            selectors: BTreeMap::new(),
            models: None,
            primitives: BTreeMap::new(),
            cell: toml::Table::new(),
        }
    }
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

/// What a work cell (the objects on the table, their simulator) adds to the generic host: its
/// own task-file tables, the stage targets read from them, defaults, and its backends.
pub trait WorkCell: Send + Sync + std::fmt::Debug {
    /// The cell's name, for messages (`cable_routing`).
    fn name(&self) -> &'static str;
    /// The top-level keys of a task file the cell reads (`clips`, `cord`, `cameras`).
    fn tables(&self) -> &'static [&'static str];
    /// Reads and checks the cell's tables of `task`: the nominal stage targets in order, or
    /// every problem found (key paths; the host adds file, line and column).
    fn read(&self, task: &Task) -> Result<Vec<ClipEstimate>, Vec<Problem>>;
    /// The JSON schema of the cell's tables: an object schema with `properties`, `required`
    /// and `definitions`.
    fn schema(&self) -> serde_json::Value;
    /// Primitives that advance the stage when a task does not say (`[stages] advance_on`).
    fn advance_on(&self) -> Vec<String>;
    /// The backends the cell can open, the default first.
    fn backends(&self) -> &'static [&'static str];
    /// The JSON schema of each backend's settings table (`[backend.NAME]`), for those that
    /// have one.
    fn backend_schemas(&self) -> Vec<(&'static str, serde_json::Value)> {
        Vec::new()
    }
    /// Opens the cell's backend `name` for an episode of `task` from `seed` (`None` when the
    /// cell has no such backend).
    fn open_backend(
        &self,
        name: &str,
        task: &Task,
        seed: u64,
    ) -> Option<Result<Box<dyn Backend>, String>>;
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
    /// The work cell that read its cell tables.
    pub cell: &'static dyn WorkCell,
    /// The stage targets (clip poses and markers) as the task file gives them, in order; the
    /// host context hands primitives estimates of them.
    pub targets: Vec<ClipEstimate>,
}

impl Task {
    /// The table the selector `name` is built with: its `[selectors.NAME]`, else the task's
    /// `[selector.config]` when `name` is the task's own selector, else empty (the selector's
    /// defaults). A task file giving both for its own selector is refused when it loads.
    pub fn selector_config(&self, name: &str) -> toml::Table {
        match self.file.selectors.get(name) {
            Some(t) => t.clone(),
            None if name == self.file.selector.name => self.file.selector.config.clone(),
            None => toml::Table::new(),
        }
    }

    /// Where the table of [`Task::selector_config`] is written, for errors: `selectors.NAME`
    /// or `selector.config`.
    pub fn selector_config_key(&self, name: &str) -> String {
        if self.file.selectors.contains_key(name) {
            format!("selectors.{name}")
        } else {
            "selector.config".to_string()
        }
    }

    /// Reads and checks a task file of the work cell `cell`.
    pub fn load(path: &Path, cell: &'static dyn WorkCell) -> Result<Self, TaskError> {
        let text = std::fs::read_to_string(path).map_err(|source| TaskError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text, cell)
    }

    /// Parses task text of the work cell `cell`; `path` names it in errors. Everything is
    /// checked, host tables and the cell's, before the task is returned.
    pub fn parse(path: &Path, text: &str, cell: &'static dyn WorkCell) -> Result<Self, TaskError> {
        let file: TaskFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            TaskError::Parse {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        let mut problems = Vec::new();
        for key in file.cell.keys() {
            if !cell.tables().contains(&key.as_str()) {
                problems.push(Problem {
                    path: vec![Key::Name(key.clone())],
                    message: format!(
                        "unknown table or key: a task file has {}, and the {} cell's {}",
                        host_keys().join(", "),
                        cell.name(),
                        cell.tables().join(", ")
                    ),
                });
            }
        }
        problems.extend(crate::validate::check(&file, cell));
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("task")
            .to_string();
        let mut task = Self {
            name,
            path: path.to_path_buf(),
            file,
            text: text.to_string(),
            cell,
            targets: Vec::new(),
        };
        if problems.is_empty() {
            match cell.read(&task) {
                Ok(targets) => task.targets = targets,
                Err(p) => problems = p,
            }
        }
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
        Ok(task)
    }

    /// The marker colour of each stage target, in order.
    pub fn marker_colours(&self) -> Vec<[u8; 3]> {
        self.targets.iter().map(|t| t.marker).collect()
    }

    /// The primitives that advance the stage: the task's `[stages] advance_on`, or the cell's.
    pub fn advance_on(&self) -> Vec<String> {
        self.file
            .stages
            .advance_on
            .clone()
            .unwrap_or_else(|| self.cell.advance_on())
    }

    /// The backend to open: the task's `[backend] name`, or the cell's default, or `null`.
    pub fn backend_name(&self) -> &str {
        self.file
            .backend
            .name
            .as_deref()
            .or_else(|| self.cell.backends().first().copied())
            .unwrap_or(crate::backends::NULL)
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

    /// An invalid-task error at the value `keys` (see [`Task::error_at`]).
    pub fn invalid_at(&self, keys: &[&str], message: &str) -> TaskError {
        let path = crate::validate::parse_keys(keys);
        TaskError::Invalid {
            path: self.path.clone(),
            at: crate::validate::locate(&self.text, &path).map(|o| line_col(&self.text, o)),
            message: message.to_string(),
        }
    }

    /// The task's models directory, resolved against the task file's directory.
    pub fn models_dir(&self) -> Option<PathBuf> {
        let m = self.file.models.as_ref()?;
        let base = self.path.parent().unwrap_or(Path::new("."));
        Some(base.join(m))
    }
}

/// The host's top-level keys of a task file (the rest belong to the work cell), read off
/// `TaskFile`'s schema so that the list cannot drift from the struct.
pub fn host_keys() -> Vec<String> {
    schemars::schema_for!(TaskFile)
        .schema
        .object
        .map(|o| o.properties.keys().cloned().collect())
        .unwrap_or_default()
}

/// The JSON schema of task files of `cell` with every loaded plugin's configuration table:
/// each primitive's under `primitives.NAME`, each selector's under `selectors.NAME` and under
/// `selector.config` (any of them). Editors validate TOML against it (e.g. with taplo).
pub fn schema_json(registry: &crate::registry::Registry, cell: &dyn WorkCell) -> String {
    use serde_json::{json, Map, Value};
    let mut root = match serde_json::to_value(schemars::schema_for!(TaskFile)) {
        Ok(v) => v,
        Err(_) => return String::new(),
    };
    let mut defs: Map<String, Value> = root
        .get("definitions")
        .and_then(|d| d.as_object().cloned())
        .unwrap_or_default();
    // A plugin's or the cell's own definitions join the root's; their refs already point there.
    let mut adopt = |mut v: Value| -> Value {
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
    let parse = |s: &str| serde_json::from_str(s).unwrap_or(json!({}));
    let prims: Map<String, Value> = registry
        .primitives
        .iter()
        .map(|(name, p)| (name.clone(), adopt(parse(&p.entry.config_schema()))))
        .collect();
    let by_selector: Map<String, Value> = registry
        .selectors
        .iter()
        .map(|(name, s)| (name.clone(), adopt(parse(&s.entry.config_schema()))))
        .collect();
    let sels: Vec<Value> = by_selector.values().cloned().collect();
    let cell_schema = adopt(cell.schema());
    let backends: Map<String, Value> = cell
        .backend_schemas()
        .into_iter()
        .map(|(name, v)| (name.to_string(), adopt(v)))
        .collect();
    if let Some(p) = root.pointer_mut("/properties/primitives") {
        p["properties"] = Value::Object(prims);
    }
    if let Some(p) = root.pointer_mut("/properties/selectors") {
        p["properties"] = Value::Object(by_selector);
    }
    if let (Some(props), Some(cell_props)) = (
        root.get_mut("properties").and_then(|p| p.as_object_mut()),
        cell_schema.get("properties").and_then(|p| p.as_object()),
    ) {
        for (k, v) in cell_props {
            props.insert(k.clone(), v.clone());
        }
    }
    let mut required: Vec<Value> = root
        .get("required")
        .and_then(|r| r.as_array().cloned())
        .unwrap_or_default();
    required.extend(
        cell_schema
            .get("required")
            .and_then(|r| r.as_array().cloned())
            .unwrap_or_default(),
    );
    root["required"] = Value::Array(required);
    root["additionalProperties"] = Value::Bool(false);
    // Settings tables only for the backends that have them: any other key is an error.
    if let Some(d) = defs.get_mut("BackendEntry") {
        for (name, v) in backends {
            d["properties"][name] = v;
        }
        d["additionalProperties"] = Value::Bool(false);
    }
    if !sels.is_empty() {
        if let Some(d) = defs.get_mut("SelectorEntry") {
            d["properties"]["config"] = json!({ "anyOf": sels });
        }
    }
    root["definitions"] = Value::Object(defs);
    serde_json::to_string_pretty(&root).unwrap_or_default() + "\n"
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
    use crate::testing::PointCell;

    const GOOD: &str = r#"
description = "one target"
[[clips]]
x = 0.0
y = 0.0
yaw_deg = 10.0
[selector]
name = "state_machine"
"#;

    fn check(text: &str) -> Result<Task, TaskError> {
        Task::parse(Path::new("configs/tasks/t.toml"), text, &PointCell)
    }

    #[test]
    fn good_task_parses_with_defaults_from_host_and_cell() {
        let t = check(GOOD).expect("valid");
        assert_eq!(t.name, "t");
        assert_eq!(t.file.budgets, Budgets::default());
        assert_eq!(t.targets.len(), 1);
        assert_eq!(t.advance_on(), PointCell.advance_on());
        assert_eq!(t.backend_name(), "null");
    }

    #[test]
    fn errors_name_file_line_column_and_key() {
        let cases = [
            (
                GOOD.replace("[selector]", "[limits]\nmax_sped = 0.1\n[selector]"),
                "unknown field `max_sped`",
                8,
            ),
            (GOOD.replace("name = ", "name = 3 #"), "invalid type", 8),
            (
                GOOD.replace("[selector]", "[selector"),
                "invalid table header",
                7,
            ),
            (
                GOOD.replace("[selector]", "[limts]\n[selector]"),
                "limts: unknown table or key",
                7,
            ),
            (
                GOOD.replace("x = 0.0", "x = \"left\""),
                "clips[0].x: invalid type",
                4,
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
    }

    #[test]
    fn other_selectors_get_their_own_tables() {
        let text = format!(
            "{GOOD}[selector.config]\nroute = \"route\"\n[selectors.learned]\nadvance_confidence = 0.6\n"
        );
        let t = check(&text).expect("valid");
        assert_eq!(
            t.selector_config("state_machine")["route"].as_str(),
            Some("route")
        );
        assert_eq!(
            t.selector_config("learned")["advance_confidence"].as_float(),
            Some(0.6)
        );
        assert!(t.selector_config("flat_bc").is_empty(), "defaults");
        assert_eq!(t.selector_config_key("learned"), "selectors.learned");
        assert_eq!(t.selector_config_key("state_machine"), "selector.config");
        // The default selector's table under `[selectors]` serves when `[selector.config]` is empty.
        let t = check(&format!("{GOOD}[selectors.state_machine]\nroute = \"r\"\n")).expect("valid");
        assert_eq!(
            t.selector_config("state_machine")["route"].as_str(),
            Some("r")
        );
        assert_eq!(
            t.selector_config_key("state_machine"),
            "selectors.state_machine"
        );
        // Not both.
        let e = check(&format!(
            "{GOOD}[selector.config]\nroute = \"a\"\n[selectors.state_machine]\nroute = \"b\"\n"
        ))
        .expect_err("twice")
        .to_string();
        assert!(
            e.contains("selectors.state_machine") && e.contains("once"),
            "{e}"
        );
        assert!(e.starts_with("configs/tasks/t.toml:11:"), "{e}");
    }
}
