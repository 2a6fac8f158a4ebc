//! Full validation of a parsed task file: every number finite and inside a stated range, and
//! every safety limit within the host's hard limits (a task may tighten them, never loosen
//! them). Errors name the key and, where the value is in the file, its line and column.

use std::ops::RangeInclusive;

use crate::task::TaskFile;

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

struct Checker {
    path: Vec<Key>,
    problems: Vec<Problem>,
}

impl Checker {
    fn at<R>(&mut self, key: Key, f: impl FnOnce(&mut Self) -> R) -> R {
        self.path.push(key);
        let r = f(self);
        self.path.pop();
        r
    }

    fn name<R>(&mut self, key: &str, f: impl FnOnce(&mut Self) -> R) -> R {
        self.at(Key::Name(key.to_string()), f)
    }

    fn fail(&mut self, message: String) {
        self.problems.push(Problem {
            path: self.path.clone(),
            message,
        });
    }

    fn num(&mut self, key: &str, v: f64, range: RangeInclusive<f64>, unit: &str) {
        self.name(key, |c| c.in_range(v, range, unit))
    }

    fn in_range(&mut self, v: f64, range: RangeInclusive<f64>, unit: &str) {
        if !v.is_finite() || !range.contains(&v) {
            self.fail(format!(
                "{v} is outside {}..={} {unit}",
                range.start(),
                range.end()
            ));
        }
    }

    fn positive(&mut self, key: &str, v: f64, max: f64, unit: &str) {
        self.name(key, |c| {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                c.fail(format!("{v} must be above 0 and at most {max} {unit}"));
            }
        })
    }

    fn int(&mut self, key: &str, v: u64, range: RangeInclusive<u64>) {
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

    fn vec3(&mut self, key: &str, v: [f64; 3], lo: [f64; 3], hi: [f64; 3], unit: &str) {
        self.name(key, |c| {
            for k in 0..3 {
                c.num_at(k, v[k], lo[k]..=hi[k], unit);
            }
        })
    }

    fn num_at(&mut self, i: usize, v: f64, range: RangeInclusive<f64>, unit: &str) {
        self.at(Key::Index(i), |c| c.in_range(v, range, unit))
    }
}

/// Most clips a task may have.
pub const MAX_CLIPS: usize = 8;
/// Largest camera image side (pixels).
pub const MAX_IMAGE_SIDE: usize = 2048;

/// Every problem of `file`, in file order.
pub fn check(file: &TaskFile) -> Vec<Problem> {
    let mut c = Checker {
        path: Vec::new(),
        problems: Vec::new(),
    };
    if file.clips.len() > MAX_CLIPS {
        c.name("clips", |c| {
            c.fail(format!("{} clips; at most {MAX_CLIPS}", file.clips.len()))
        });
    }
    c.name("clips", |c| {
        for (i, clip) in file.clips.iter().enumerate() {
            c.at(Key::Index(i), |c| {
                c.num("x", clip.x, -1.0..=1.0, "m");
                c.num("y", clip.y, -1.0..=1.0, "m");
                c.num("yaw_deg", clip.yaw_deg, -360.0..=360.0, "degrees");
            })
        }
    });
    c.name("cord", |c| {
        if let Some([x, y]) = file.cord.anchor {
            c.name("anchor", |c| {
                c.num_at(0, x, -1.0..=1.0, "m");
                c.num_at(1, y, -1.0..=1.0, "m");
            })
        }
        if let Some(p) = &file.cord.params {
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
    if let Some(rig) = &file.cameras {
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
                })
            }
        })
    }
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
        c.name("name", |c| {
            if !crate::backends::NAMES.contains(&file.backend.name.as_str()) {
                c.fail(format!(
                    "{:?} is not a backend of this host ({})",
                    file.backend.name,
                    crate::backends::NAMES.join(", ")
                ))
            }
        })
    });
    c.problems
}

/// A key path from dotted parts with `[i]` indices (`primitives.pickup`, `grasp.offsets[1]`).
pub fn parse_keys(parts: &[&str]) -> Vec<Key> {
    let mut out = Vec::new();
    for part in parts {
        for seg in part.split('.').filter(|s| !s.is_empty()) {
            let mut rest = seg;
            if let Some(i) = rest.find('[') {
                out.push(Key::Name(rest[..i].to_string()));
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

    use rand::{Rng, SeedableRng};

    use crate::task::{Task, TaskError};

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

    fn invalid(text: &str) -> String {
        match Task::parse(Path::new("t.toml"), text) {
            Err(e @ TaskError::Invalid { .. }) => e.to_string(),
            other => panic!("expected an invalid task, got {:?}", other.map(|t| t.name)),
        }
    }

    const ONE: &str =
        "[[clips]]\nx = 0.0\ny = 0.0\nyaw_deg = 0.0\nmarker = \"red\"\n[selector]\nname = \"s\"\n";

    #[test]
    fn values_out_of_range_are_refused_with_their_line_and_column() {
        let e = invalid(&ONE.replace("x = 0.0", "x = 1e16"));
        assert!(
            e.starts_with("t.toml:2:5: clips[0].x: 10000000000000000 is outside"),
            "{e}"
        );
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
        assert!(e.contains("backend.name") && e.contains("sim, null"), "{e}");
    }

    #[test]
    fn a_camera_too_large_to_allocate_is_refused() {
        let (_, text) = shipped()
            .into_iter()
            .find(|(p, _)| p.ends_with("one_clip_a.toml"))
            .expect("one_clip_a");
        let task = Task::parse(Path::new("t.toml"), &text).expect("valid");
        let mut file = task.file.clone();
        let mut rig = tether_sim::CameraRig::default();
        rig.top.width = 4_294_967_296;
        file.cameras = Some(rig);
        let problems = super::check(&file);
        assert!(
            problems.iter().any(|p| p.key() == "cameras.top.width"),
            "{problems:?}"
        );
    }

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
            match Task::parse(Path::new("fuzz.toml"), &t)
                .and_then(|task| task.scene(0).map(|s| (task, s)))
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
