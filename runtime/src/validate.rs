//! Full validation of a parsed task file: every number finite and inside a stated range, and
//! every safety limit within the host's hard limits (a task may tighten them, never loosen
//! them). Errors name the key and, where the value is in the file, its line and column.

use std::ops::RangeInclusive;

use serde::de::DeserializeOwned;

use crate::task::{TaskFile, WorkCell};

/// The host's hard limits: no task may go past them.
pub mod hard {
    /// The workspace box no task may leave (m, base frame): the simulated cell's table and the
    /// reach over it.
    pub const WORKSPACE_MIN: [f64; 3] = [-0.8, -0.6, 0.0];
    /// Upper corner of the hard workspace box (m).
    pub const WORKSPACE_MAX: [f64; 3] = [0.8, 0.6, 0.6];
    /// Fastest TCP speed any task may allow (m/s).
    pub const MAX_SPEED: f64 = 0.5;
    /// Fastest yaw rate any task may allow (rad/s).
    pub const MAX_YAW_RATE: f64 = 2.0;
    /// Commands past this many times the limit are always rejected, never clamped.
    pub const MAX_REJECT_FACTOR: f64 = 10.0;
}

/// One problem: the key path (`clips[0].x`) and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Keys from the root, with array indices.
    pub path: Vec<Key>,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// One step of a key path.
#[derive(Debug, Clone, PartialEq)]
pub enum Key {
    /// A table key.
    Name(String),
    /// An array index.
    Index(usize),
}

impl Problem {
    /// The key path as written in TOML terms, e.g. `clips[0].x`.
    pub fn key(&self) -> String {
        let mut s = String::new();
        for k in &self.path {
            match k {
                Key::Name(n) if s.is_empty() => s += n,
                Key::Name(n) => {
                    s.push('.');
                    s += n
                }
                Key::Index(i) => s += &format!("[{i}]"),
            }
        }
        s
    }
}

/// Collects problems while walking a parsed file (host tables here, a cell's in its crate).
#[derive(Debug, Default)]
pub struct Checker {
    path: Vec<Key>,
    problems: Vec<Problem>,
}

impl Checker {
    /// The problems found, in the order they were found.
    pub fn into_problems(self) -> Vec<Problem> {
        self.problems
    }

    /// Runs `f` one key deeper.
    pub fn at<R>(&mut self, key: Key, f: impl FnOnce(&mut Self) -> R) -> R {
        self.path.push(key);
        let r = f(self);
        self.path.pop();
        r
    }

    /// Runs `f` under the table key `key`.
    pub fn name<R>(&mut self, key: &str, f: impl FnOnce(&mut Self) -> R) -> R {
        self.at(Key::Name(key.to_string()), f)
    }

    /// A problem with the value at the current path.
    pub fn fail(&mut self, message: String) {
        self.problems.push(Problem {
            path: self.path.clone(),
            message,
        });
    }

    /// `key` must be finite and in `range` (`unit` names its unit in the message).
    pub fn num(&mut self, key: &str, v: f64, range: RangeInclusive<f64>, unit: &str) {
        self.name(key, |c| c.in_range(v, range, unit))
    }

    /// The value at the current path must be finite and in `range`.
    pub fn in_range(&mut self, v: f64, range: RangeInclusive<f64>, unit: &str) {
        if !v.is_finite() || !range.contains(&v) {
            self.fail(format!(
                "{v} is outside {}..={} {unit}",
                range.start(),
                range.end()
            ));
        }
    }

    /// `key` must be finite, above 0 and at most `max`.
    pub fn positive(&mut self, key: &str, v: f64, max: f64, unit: &str) {
        self.name(key, |c| {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                c.fail(format!("{v} must be above 0 and at most {max} {unit}"));
            }
        })
    }

    /// The integer `key` must be in `range`.
    pub fn int(&mut self, key: &str, v: u64, range: RangeInclusive<u64>) {
        self.name(key, |c| {
            if !range.contains(&v) {
                c.fail(format!(
                    "{v} is outside {}..={}",
                    range.start(),
                    range.end()
                ));
            }
        })
    }

    /// Each coordinate of `key` must be finite and between `lo` and `hi`.
    pub fn vec3(&mut self, key: &str, v: [f64; 3], lo: [f64; 3], hi: [f64; 3], unit: &str) {
        self.name(key, |c| {
            for k in 0..3 {
                c.num_at(k, v[k], lo[k]..=hi[k], unit);
            }
        })
    }

    /// Element `i` of the current array must be finite and in `range`.
    pub fn num_at(&mut self, i: usize, v: f64, range: RangeInclusive<f64>, unit: &str) {
        self.at(Key::Index(i), |c| c.in_range(v, range, unit))
    }
}

/// Every problem of the host's tables of `file`, in file order; `cell` names the backends
/// its tasks may ask for.
pub fn check(file: &TaskFile, cell: &dyn WorkCell) -> Vec<Problem> {
    let mut c = Checker::default();
    c.name("workspace", |c| {
        let w = &file.workspace;
        c.vec3(
            "min",
            w.min,
            hard::WORKSPACE_MIN,
            hard::WORKSPACE_MAX,
            "m (the host's hard box)",
        );
        c.vec3(
            "max",
            w.max,
            hard::WORKSPACE_MIN,
            hard::WORKSPACE_MAX,
            "m (the host's hard box)",
        );
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN bounds are refused too
        if (0..3).any(|k| !(w.min[k] < w.max[k])) {
            c.fail(format!(
                "min {:?} must be below max {:?} on every axis",
                w.min, w.max
            ));
        }
    });
    c.name("limits", |c| {
        let l = &file.limits;
        c.positive(
            "max_speed",
            l.max_speed,
            hard::MAX_SPEED,
            "m/s (the host's hard limit)",
        );
        c.positive(
            "max_yaw_rate",
            l.max_yaw_rate,
            hard::MAX_YAW_RATE,
            "rad/s (the host's hard limit)",
        );
        c.num(
            "reject_factor",
            l.reject_factor,
            1.0..=hard::MAX_REJECT_FACTOR,
            "(the host's hard limit)",
        );
    });
    c.name("budgets", |c| {
        let b = &file.budgets;
        c.int(
            "primitives_per_clip",
            b.primitives_per_clip as u64,
            1..=1000,
        );
        c.int(
            "primitives_per_episode",
            b.primitives_per_episode as u64,
            1..=10_000,
        );
        c.int(
            "ticks_per_primitive",
            b.ticks_per_primitive as u64,
            1..=100_000,
        );
        c.int(
            "actions_per_episode",
            b.actions_per_episode as u64,
            0..=1_000_000,
        );
    });
    c.name("estimation", |c| {
        c.num(
            "position_sigma",
            file.estimation.position_sigma,
            0.0..=0.05,
            "m",
        );
        c.num(
            "yaw_sigma_deg",
            file.estimation.yaw_sigma_deg,
            0.0..=30.0,
            "degrees",
        );
    });
    c.name("watchdog", |c| {
        c.num("deadline", file.watchdog.deadline, 0.01..=60.0, "s");
    });
    c.name("backend", |c| {
        c.name("name", |c| match &file.backend.name {
            Some(name) if !crate::backends::names(cell).contains(&name.as_str()) => {
                c.fail(format!(
                    "{name:?} is not a backend of this host ({})",
                    crate::backends::names(cell).join(", ")
                ))
            }
            _ => {}
        });
        // The flattened settings also catch misspelt keys of `[backend]` itself.
        for (key, value) in &file.backend.settings {
            c.name(key, |c| {
                if !crate::backends::names(cell).contains(&key.as_str()) {
                    c.fail(format!(
                        "no backend {key:?} to take these settings (this host has {}; the \
                         backend to run is `name`)",
                        crate::backends::names(cell).join(", ")
                    ))
                } else if !value.is_table() {
                    c.fail(format!("must be the settings table `[backend.{key}]`"))
                }
            })
        }
    });
    c.name("selectors", |c| {
        if !file.selector.config.is_empty() && file.selectors.contains_key(&file.selector.name) {
            c.name(&file.selector.name, |c| {
                c.fail(format!(
                    "{:?} is the task's selector and already has `[selector.config]`: give its \
                     table once",
                    file.selector.name
                ))
            })
        }
    });
    c.problems
}

/// Deserialises the value under the top-level key `key` of a task file (a cell's table) as a
/// `T`, or `None` when absent; a mismatch is a problem at the key path of the bad value.
pub fn table<T: DeserializeOwned>(cell: &toml::Table, key: &str) -> Result<Option<T>, Problem> {
    let Some(v) = cell.get(key) else {
        return Ok(None);
    };
    serde_path_to_error::deserialize(v.clone())
        .map(Some)
        .map_err(|e| {
            let mut path = vec![Key::Name(key.to_string())];
            let inner = e.path().to_string();
            if inner != "." {
                path.extend(parse_keys(&[&inner]));
            }
            // The first line: toml repeats the key path on the next ("in `y`").
            let message = e.into_inner().to_string();
            let message = message.lines().next().unwrap_or_default().to_string();
            Problem {
                path,
                message: message.trim().to_string(),
            }
        })
}

/// A key path from dotted parts with `[i]` indices (`primitives.pickup`, `grasp.offsets[1]`).
pub fn parse_keys(parts: &[&str]) -> Vec<Key> {
    let mut out = Vec::new();
    for part in parts {
        for seg in part.split('.').filter(|s| !s.is_empty()) {
            let mut rest = seg;
            if let Some(i) = rest.find('[') {
                if i > 0 {
                    out.push(Key::Name(rest[..i].to_string()));
                }
                rest = &rest[i..];
                while let (Some(a), Some(b)) = (rest.find('['), rest.find(']')) {
                    if let Ok(n) = rest[a + 1..b].parse() {
                        out.push(Key::Index(n));
                    }
                    rest = &rest[b + 1..];
                }
            } else {
                out.push(Key::Name(rest.to_string()));
            }
        }
    }
    out
}

/// The 0-based byte offset in `text` where the value at `path` is written, if it is.
pub fn locate(text: &str, path: &[Key]) -> Option<usize> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut best = None;
    for k in path {
        let next = match k {
            Key::Name(n) => item.get(n.as_str()),
            Key::Index(i) => item.get(*i),
        };
        match next {
            Some(n) => {
                item = n;
                if let Some(s) = item_span(item) {
                    best = Some(s);
                }
            }
            None => break,
        }
    }
    best
}

fn item_span(item: &toml_edit::Item) -> Option<usize> {
    match item {
        toml_edit::Item::Value(v) => v.span().map(|s| s.start),
        toml_edit::Item::Table(t) => t.span().map(|s| s.start),
        toml_edit::Item::ArrayOfTables(a) => a.span().map(|s| s.start),
        toml_edit::Item::None => None,
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::task::{Task, TaskError};
    use crate::testing::PointCell;

    fn invalid(text: &str) -> String {
        match Task::parse(Path::new("t.toml"), text, &PointCell) {
            Err(e @ TaskError::Invalid { .. }) => e.to_string(),
            other => panic!("expected an invalid task, got {:?}", other.map(|t| t.name)),
        }
    }

    const ONE: &str = "[[clips]]\nx = 0.0\ny = 0.0\nyaw_deg = 0.0\n\n[selector]\nname = \"s\"\n";

    #[test]
    fn values_out_of_range_are_refused_with_their_line_and_column() {
        let e = invalid(&format!("{ONE}[limits]\nmax_speed = inf\n"));
        assert!(e.starts_with("t.toml:9:13: limits.max_speed"), "{e}");
        let e = invalid(&format!("{ONE}[limits]\nreject_factor = nan\n"));
        assert!(e.contains("limits.reject_factor: NaN"), "{e}");
        let e = invalid(&format!(
            "{ONE}[workspace]\nmin = [-2.0, -0.4, 0.0]\nmax = [0.5, 0.4, 0.4]\n"
        ));
        assert!(
            e.starts_with(
                "t.toml:9:8: workspace.min[0]: -2 is outside -0.8..=0.8 m (the host's hard box)"
            ),
            "{e}"
        );
        let e = invalid(&format!("{ONE}[limits]\nmax_speed = 3.0\n"));
        assert!(
            e.contains("the host's hard limit"),
            "a task may not loosen the host's limits: {e}"
        );
        let e = invalid(&format!("{ONE}[backend]\nname = \"franka9\"\n"));
        assert!(e.contains("backend.name") && e.contains("null"), "{e}");
        let e = invalid(&format!("{ONE}[backend]\nnmae = \"null\"\n"));
        assert!(
            e.contains("backend.nmae") && e.contains("no backend"),
            "{e}"
        );
        let e = invalid(&format!("{ONE}[backend]\nnull = 3\n"));
        assert!(
            e.contains("backend.null") && e.contains("settings table"),
            "{e}"
        );
    }

    #[test]
    fn a_cell_table_that_does_not_match_names_the_bad_value() {
        let e = invalid(&ONE.replace("y = 0.0", "y = [1]"));
        assert!(e.starts_with("t.toml:3:5: clips[0].y: invalid type"), "{e}");
        let e = invalid(&ONE.replace("y = 0.0", "y = 0.0\nz = 1.0"));
        assert!(
            e.starts_with("t.toml:4:5: clips[0].z: unknown field"),
            "{e}"
        );
        let e = invalid(&ONE.replace("x = 0.0", "x = 1e16"));
        assert!(
            e.starts_with("t.toml:2:5: clips[0].x: 10000000000000000 is outside"),
            "{e}"
        );
    }

    #[test]
    fn key_paths_parse_back() {
        let p = super::parse_keys(&["primitives.pickup", "grasp.offsets[1]"]);
        let problem = super::Problem {
            path: p,
            message: String::new(),
        };
        assert_eq!(problem.key(), "primitives.pickup.grasp.offsets[1]");
    }
}
