//! The dataset writer: one Parquet file per episode, metadata rewritten after each.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch,
    StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value as Json};

use crate::feature::{Feature, FeatureKind, Value};
use crate::stats::Running;
use crate::{DatasetError, CHUNK_SIZE, CODEBASE_VERSION};

/// The dataset's metadata files, relative to its root.
pub(crate) const INFO: &str = "meta/info.json";
pub(crate) const STATS: &str = "meta/stats.json";
pub(crate) const TASKS: &str = "meta/tasks.parquet";
pub(crate) const EPISODES_TABLE: &str = "meta/episodes/chunk-000/file-000.parquet";

/// What the episodes table says about an episode beyond LeRobot's columns.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// The kind of demonstration (`insertion`, `recovery`).
    pub kind: String,
    /// Whether it ended in success.
    pub success: bool,
    /// The collector's attempt (the index its seed derives from) that produced it: a
    /// resumed collection continues after the last one.
    pub attempt: u64,
}

#[derive(Clone, Debug)]
pub(crate) struct EpisodeMeta {
    pub(crate) index: usize,
    pub(crate) task_index: usize,
    pub(crate) length: usize,
    pub(crate) from: usize,
    pub(crate) summary: EpisodeSummary,
}

/// Writes a dataset episode by episode.
pub struct DatasetWriter {
    root: PathBuf,
    fps: u32,
    robot_type: String,
    features: Vec<Feature>,
    tasks: Vec<String>,
    extra: Json,
    episodes: Vec<EpisodeMeta>,
    total_frames: usize,
    stats: BTreeMap<String, Running>,
    progress: Json,
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path`'s temporary name (synced) and returns that name.
fn stage_bytes(path: &Path, bytes: &[u8]) -> Result<PathBuf, DatasetError> {
    let tmp = tmp_path(path);
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    Ok(tmp)
}

/// The temporary name a file is written under before it is renamed into place. Readers
/// (LeRobot globs `*.parquet`) never see it.
pub(crate) fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(PARTIAL);
    path.with_file_name(name)
}

/// The suffix of a file not yet in the dataset.
pub(crate) const PARTIAL: &str = ".partial";

/// Writes `batch` to `path`'s temporary name (synced) and returns that name.
fn stage_parquet(path: &Path, batch: &RecordBatch) -> Result<PathBuf, DatasetError> {
    let pq = |e: parquet::errors::ParquetError| DatasetError::Parquet {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let tmp = tmp_path(path);
    let file = File::create(&tmp).map_err(io(&tmp))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(pq)?;
    w.write(batch).map_err(pq)?;
    let file = w.into_inner().map_err(pq)?;
    file.sync_all().map_err(io(&tmp))?;
    Ok(tmp)
}

/// Renames a staged file into place.
fn commit(tmp: &Path, path: &Path) -> Result<(), DatasetError> {
    std::fs::rename(tmp, path).map_err(io(path))
}

/// The directory a new dataset is built in before it appears at `root` in one rename.
fn staging_dir(root: &Path) -> PathBuf {
    let mut name = std::ffi::OsString::from(".");
    name.push(root.file_name().unwrap_or_default());
    name.push(PARTIAL);
    root.with_file_name(name)
}

fn png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(rgb).map_err(|e| e.to_string())?;
    w.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

impl DatasetWriter {
    /// Starts a dataset in `root` (created; it must not exist or be empty) with these step
    /// features, task descriptions and an extra `tether` entry for `meta/info.json`. The
    /// dataset is built beside `root` and appears there whole: a writer killed before leaves
    /// `root` as it was.
    pub fn create(
        root: &Path,
        fps: u32,
        robot_type: &str,
        features: Vec<Feature>,
        tasks: Vec<String>,
        extra: Json,
    ) -> Result<Self, DatasetError> {
        if root.file_name().is_none() || root.ends_with("..") {
            // The dataset is built beside its directory and renamed into place.
            return Err(DatasetError::Io {
                path: root.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "name the dataset's directory (for example ../NAME), not the current or a parent one",
                ),
            });
        }
        if root.exists() {
            let empty = std::fs::read_dir(root).map_err(io(root))?.next().is_none();
            if !empty {
                return Err(DatasetError::NotEmpty {
                    path: root.to_path_buf(),
                    resumable: root.join("meta/info.json").is_file(),
                });
            }
        }
        let staging = staging_dir(root);
        if staging.exists() {
            // Left by a writer killed while it created this dataset.
            std::fs::remove_dir_all(&staging).map_err(io(&staging))?;
        }
        for d in ["meta/episodes/chunk-000", "data/chunk-000"] {
            let p = staging.join(d);
            std::fs::create_dir_all(&p).map_err(io(&p))?;
        }
        let stats = features
            .iter()
            .map(|f| (f.name.clone(), Running::new(f.stats_dim())))
            .collect();
        let mut w = Self {
            root: staging.clone(),
            fps,
            robot_type: robot_type.to_string(),
            features,
            tasks,
            extra,
            episodes: Vec::new(),
            total_frames: 0,
            stats,
            progress: Json::Null,
        };
        for (tmp, path) in [w.stage_tasks()?, w.stage_info()?] {
            commit(&tmp, &path)?;
        }
        if root.exists() {
            std::fs::remove_dir(root).map_err(io(root))?;
        }
        std::fs::rename(&staging, root).map_err(io(root))?;
        w.root = root.to_path_buf();
        Ok(w)
    }

    /// Opens the dataset in `root` to add episodes, written before with the same fps,
    /// features and tasks: a file a killed writer left half-committed is completed or
    /// dropped, and the statistics continue exactly where they stopped. `extra` must equal
    /// the `tether` entry of `meta/info.json` but for its `command`, which it replaces (the
    /// command that reproduces the whole dataset).
    pub fn resume(
        root: &Path,
        fps: u32,
        robot_type: &str,
        features: Vec<Feature>,
        tasks: Vec<String>,
        extra: Json,
    ) -> Result<Self, DatasetError> {
        let found = crate::resume::open(root, fps, &features, &tasks, &extra)?;
        let w = Self {
            root: root.to_path_buf(),
            fps,
            robot_type: robot_type.to_string(),
            features,
            tasks,
            extra,
            episodes: found.episodes,
            total_frames: found.total_frames,
            stats: found.stats,
            progress: found.progress,
        };
        let (tmp, path) = w.stage_info()?;
        commit(&tmp, &path)?;
        Ok(w)
    }

    /// What the collector last recorded with [`DatasetWriter::set_progress`] (`null` if
    /// nothing).
    pub fn progress(&self) -> &Json {
        &self.progress
    }

    /// Records the collector's progress (attempts, tallies): written with the next episode,
    /// so that a resumed collection reports as if it had never stopped.
    pub fn set_progress(&mut self, progress: Json) {
        self.progress = progress;
    }

    /// The attempt of the last episode written, if any.
    pub fn last_attempt(&self) -> Option<u64> {
        self.episodes.last().map(|e| e.summary.attempt)
    }

    /// The dataset's directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Episodes written so far.
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Steps written so far.
    pub fn frames(&self) -> usize {
        self.total_frames
    }

    /// The data file of episode `index`, relative to the root.
    pub fn data_file(index: usize) -> String {
        format!(
            "data/chunk-{:03}/file-{:03}.parquet",
            index / CHUNK_SIZE,
            index % CHUNK_SIZE
        )
    }

    /// Writes one complete episode: `steps[t][k]` is feature `k` at step `t`. The episode is
    /// in the dataset once this returns; a crash before leaves the dataset as it was (or,
    /// past the commit, as `resume` completes it).
    pub fn write_episode(
        &mut self,
        task_index: usize,
        steps: &[Vec<Value>],
        summary: EpisodeSummary,
    ) -> Result<usize, DatasetError> {
        let index = self.episodes.len();
        for (tmp, path) in &self.stage_episode(task_index, steps, summary)? {
            commit(tmp, path)?;
        }
        Ok(index)
    }

    /// Stages an episode's files under temporary names, in the order they must be renamed
    /// (the episodes table first: that rename commits the episode), and counts it in.
    fn stage_episode(
        &mut self,
        task_index: usize,
        steps: &[Vec<Value>],
        summary: EpisodeSummary,
    ) -> Result<[(PathBuf, PathBuf); 4], DatasetError> {
        let index = self.episodes.len();
        let bad = |step: usize, reason: String| DatasetError::BadStep {
            episode: index,
            step,
            reason,
        };
        if steps.is_empty() {
            return Err(bad(0, "an episode needs at least one step".into()));
        }
        if task_index >= self.tasks.len() {
            return Err(bad(0, format!("task index {task_index} out of range")));
        }
        for (t, step) in steps.iter().enumerate() {
            if step.len() != self.features.len() {
                return Err(bad(
                    t,
                    format!("{} values for {} features", step.len(), self.features.len()),
                ));
            }
            for (v, f) in step.iter().zip(&self.features) {
                if !v.fits(&f.kind) {
                    return Err(bad(
                        t,
                        format!("value for {:?} does not fit {:?}", f.name, f.kind),
                    ));
                }
                if let Value::Vector(x) = v {
                    if x.iter().any(|a| !a.is_finite()) {
                        return Err(bad(t, format!("{:?} holds NaN or infinity", f.name)));
                    }
                }
            }
        }
        let from = self.total_frames;
        let n = steps.len();
        let path = self.root.join(Self::data_file(index));
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
        }
        let batch = self.episode_batch(index, task_index, from, steps, &path)?;
        let saved_stats = self.stats.clone();
        self.update_stats(steps);
        self.episodes.push(EpisodeMeta {
            index,
            task_index,
            length: n,
            from,
            summary,
        });
        self.total_frames += n;
        // Everything is staged under temporary names first; renaming the episodes table is
        // the commit, then the data and the totals follow it. Readers never see a data file
        // that no table lists, and a writer killed anywhere leaves a dataset that `resume`
        // completes (the table was renamed) or rolls back (it was not).
        let staged = (|| {
            let data = (stage_parquet(&path, &batch)?, path.clone());
            let stats = self.stage_stats()?;
            let info = self.stage_info()?;
            let table = self.stage_episodes_table()?;
            Ok::<_, DatasetError>([table, data, stats, info])
        })();
        staged.inspect_err(|_| {
            self.stats = saved_stats;
            self.episodes.pop();
            self.total_frames = from;
            for p in [
                path.clone(),
                self.root.join(EPISODES_TABLE),
                self.root.join(STATS),
                self.root.join(INFO),
            ] {
                let _ = std::fs::remove_file(tmp_path(&p));
            }
        })
    }

    fn episode_batch(
        &self,
        index: usize,
        task_index: usize,
        from: usize,
        steps: &[Vec<Value>],
        path: &Path,
    ) -> Result<RecordBatch, DatasetError> {
        let n = steps.len();
        let mut fields = Vec::new();
        let mut columns: Vec<ArrayRef> = Vec::new();
        for (k, f) in self.features.iter().enumerate() {
            let (field, col): (Field, ArrayRef) = match &f.kind {
                FeatureKind::Image { .. } => {
                    let mut bytes = Vec::with_capacity(n);
                    for (t, s) in steps.iter().enumerate() {
                        if let Value::Rgb {
                            width,
                            height,
                            data,
                        } = &s[k]
                        {
                            bytes.push(png(*width, *height, data).map_err(|e| {
                                DatasetError::BadStep {
                                    episode: index,
                                    step: t,
                                    reason: format!("PNG encoding of {:?}: {e}", f.name),
                                }
                            })?);
                        }
                    }
                    let struct_fields = Fields::from(vec![
                        Field::new("bytes", DataType::Binary, true),
                        Field::new("path", DataType::Utf8, true),
                    ]);
                    let paths: Vec<String> = (0..n).map(|t| format!("frame_{t:06}.png")).collect();
                    let arr = StructArray::new(
                        struct_fields.clone(),
                        vec![
                            Arc::new(BinaryArray::from_iter_values(bytes.iter())) as ArrayRef,
                            Arc::new(StringArray::from_iter_values(paths.iter())) as ArrayRef,
                        ],
                        None,
                    );
                    (
                        Field::new(&f.name, DataType::Struct(struct_fields), false),
                        Arc::new(arr),
                    )
                }
                FeatureKind::Vector(names) => {
                    let flat: Vec<f32> = steps
                        .iter()
                        .flat_map(|s| match &s[k] {
                            Value::Vector(v) => v.clone(),
                            _ => Vec::new(),
                        })
                        .collect();
                    let item = Arc::new(Field::new_list_field(DataType::Float32, false));
                    let arr = FixedSizeListArray::try_new(
                        item.clone(),
                        names.len() as i32,
                        Arc::new(Float32Array::from(flat)),
                        None,
                    )
                    .map_err(|e| DatasetError::Parquet {
                        path: path.to_path_buf(),
                        reason: e.to_string(),
                    })?;
                    (
                        Field::new(
                            &f.name,
                            DataType::FixedSizeList(item, names.len() as i32),
                            false,
                        ),
                        Arc::new(arr),
                    )
                }
                FeatureKind::Float => (
                    Field::new(&f.name, DataType::Float32, false),
                    Arc::new(Float32Array::from_iter_values(steps.iter().map(
                        |s| match s[k] {
                            Value::Float(x) => x,
                            _ => f32::NAN,
                        },
                    ))),
                ),
                FeatureKind::Int => (
                    Field::new(&f.name, DataType::Int64, false),
                    Arc::new(Int64Array::from_iter_values(steps.iter().map(
                        |s| match s[k] {
                            Value::Int(x) => x,
                            _ => 0,
                        },
                    ))),
                ),
                FeatureKind::Bool => (
                    Field::new(&f.name, DataType::Boolean, false),
                    Arc::new(BooleanArray::from(
                        steps
                            .iter()
                            .map(|s| matches!(s[k], Value::Bool(true)))
                            .collect::<Vec<bool>>(),
                    )),
                ),
            };
            fields.push(field);
            columns.push(col);
        }
        let ints = |name: &str, v: Vec<i64>| -> (Field, ArrayRef) {
            (
                Field::new(name, DataType::Int64, false),
                Arc::new(Int64Array::from(v)),
            )
        };
        let fps = self.fps as f32;
        for (field, col) in [
            (
                Field::new("timestamp", DataType::Float32, false),
                Arc::new(Float32Array::from_iter_values(
                    (0..n).map(|t| t as f32 / fps),
                )) as ArrayRef,
            ),
            ints("frame_index", (0..n as i64).collect()),
            ints("episode_index", vec![index as i64; n]),
            ints("index", (from as i64..(from + n) as i64).collect()),
            ints("task_index", vec![task_index as i64; n]),
        ] {
            fields.push(field);
            columns.push(col);
        }
        RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(|e| {
            DatasetError::Parquet {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        })
    }

    fn update_stats(&mut self, steps: &[Vec<Value>]) {
        for (k, f) in self.features.iter().enumerate() {
            let Some(r) = self.stats.get_mut(&f.name) else {
                continue;
            };
            for s in steps {
                match &s[k] {
                    Value::Rgb { data, .. } => {
                        // Per-channel summary of the frame in [0, 1] (every pixel).
                        let px = (data.len() / 3).max(1) as f64;
                        let (mut m, mut q) = ([0f64; 3], [0f64; 3]);
                        let (mut lo, mut hi) = ([1f64; 3], [0f64; 3]);
                        for p in data.chunks_exact(3) {
                            for c in 0..3 {
                                let x = p[c] as f64 / 255.0;
                                m[c] += x;
                                q[c] += x * x;
                                lo[c] = lo[c].min(x);
                                hi[c] = hi[c].max(x);
                            }
                        }
                        for c in 0..3 {
                            m[c] /= px;
                            q[c] /= px;
                        }
                        r.add_summary(1, &m, &q, &lo, &hi);
                    }
                    Value::Vector(v) => r.add(&v.iter().map(|x| *x as f64).collect::<Vec<_>>()),
                    Value::Float(x) => r.add(&[*x as f64]),
                    Value::Int(x) => r.add(&[*x as f64]),
                    Value::Bool(b) => r.add(&[*b as u8 as f64]),
                }
            }
        }
    }

    fn stage_episodes_table(&self) -> Result<(PathBuf, PathBuf), DatasetError> {
        let path = self.root.join(EPISODES_TABLE);
        let e = &self.episodes;
        let col = |f: &dyn Fn(&EpisodeMeta) -> i64| -> ArrayRef {
            Arc::new(Int64Array::from_iter_values(e.iter().map(f)))
        };
        let mut tasks = ListBuilder::new(StringBuilder::new());
        for m in e {
            tasks.values().append_value(&self.tasks[m.task_index]);
            tasks.append(true);
        }
        let columns: Vec<(&str, ArrayRef)> = vec![
            ("episode_index", col(&|m| m.index as i64)),
            ("tasks", Arc::new(tasks.finish())),
            ("length", col(&|m| m.length as i64)),
            ("data/chunk_index", col(&|m| (m.index / CHUNK_SIZE) as i64)),
            ("data/file_index", col(&|m| (m.index % CHUNK_SIZE) as i64)),
            ("dataset_from_index", col(&|m| m.from as i64)),
            ("dataset_to_index", col(&|m| (m.from + m.length) as i64)),
            ("meta/episodes/chunk_index", col(&|_| 0)),
            ("meta/episodes/file_index", col(&|_| 0)),
            (
                "tether/kind",
                Arc::new(StringArray::from_iter_values(
                    e.iter().map(|m| m.summary.kind.as_str()),
                )),
            ),
            (
                "tether/success",
                Arc::new(BooleanArray::from(
                    e.iter().map(|m| m.summary.success).collect::<Vec<_>>(),
                )),
            ),
            ("tether/attempt", col(&|m| m.summary.attempt as i64)),
        ];
        let batch =
            RecordBatch::try_from_iter(columns.into_iter().map(|(n, c)| (n.to_string(), c)))
                .map_err(|err| DatasetError::Parquet {
                    path: path.clone(),
                    reason: err.to_string(),
                })?;
        Ok((stage_parquet(&path, &batch)?, path))
    }

    /// `meta/tasks.parquet` as LeRobot writes it with pandas: the task string is the
    /// frame's index (LeRobot looks tasks up by `tasks.index`), `task_index` its column.
    fn stage_tasks(&self) -> Result<(PathBuf, PathBuf), DatasetError> {
        let path = self.root.join(TASKS);
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                 "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode",
                 "numpy_type": "object", "metadata": null},
            ],
            "creator": {"library": "tether-dataset", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.2.0",
        });
        let schema = Schema::new(vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("task", DataType::Utf8, false),
        ])
        .with_metadata([("pandas".to_string(), pandas.to_string())].into());
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(Int64Array::from_iter_values(0..self.tasks.len() as i64)) as ArrayRef,
                Arc::new(StringArray::from_iter_values(self.tasks.iter())) as ArrayRef,
            ],
        )
        .map_err(|e| DatasetError::Parquet {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Ok((stage_parquet(&path, &batch)?, path))
    }

    fn stage_stats(&self) -> Result<(PathBuf, PathBuf), DatasetError> {
        let mut out = serde_json::Map::new();
        for f in &self.features {
            if let Some(r) = self.stats.get(&f.name) {
                out.insert(
                    f.name.clone(),
                    r.to_json(matches!(f.kind, FeatureKind::Image { .. })),
                );
            }
        }
        let path = self.root.join(STATS);
        let text = serde_json::to_vec_pretty(&Json::Object(out)).unwrap_or_default();
        Ok((stage_bytes(&path, &text)?, path))
    }

    fn stage_info(&self) -> Result<(PathBuf, PathBuf), DatasetError> {
        let mut features = serde_json::Map::new();
        for f in &self.features {
            features.insert(f.name.clone(), f.info());
        }
        for (name, dtype) in [
            ("timestamp", "float32"),
            ("frame_index", "int64"),
            ("episode_index", "int64"),
            ("index", "int64"),
            ("task_index", "int64"),
        ] {
            features.insert(
                name.into(),
                json!({"dtype": dtype, "shape": [1], "names": null}),
            );
        }
        let info = json!({
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": self.episodes.len(),
            "total_frames": self.total_frames,
            "total_tasks": self.tasks.len(),
            "chunks_size": CHUNK_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500,
            "fps": self.fps,
            "splits": {"train": format!("0:{}", self.episodes.len())},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": null,
            "features": features,
            "tether": self.extra,
            // Not LeRobot's: what a resumed writer needs to continue exactly.
            "tether_resume": {
                "progress": self.progress,
                "stats": self
                    .stats
                    .iter()
                    .map(|(k, r)| (k.clone(), r.state()))
                    .collect::<serde_json::Map<_, _>>(),
            },
        });
        let path = self.root.join(INFO);
        let text = serde_json::to_vec_pretty(&info).unwrap_or_default();
        Ok((stage_bytes(&path, &text)?, path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn features() -> Vec<Feature> {
        vec![
            Feature::new(
                "observation.images.cam",
                FeatureKind::Image {
                    height: 2,
                    width: 2,
                },
            ),
            Feature::new("action", FeatureKind::Vector(vec!["a".into(), "b".into()])),
            Feature::new("observation.z", FeatureKind::Float),
            Feature::new("train", FeatureKind::Bool),
        ]
    }

    fn step(t: usize) -> Vec<Value> {
        vec![
            Value::Rgb {
                width: 2,
                height: 2,
                data: vec![t as u8; 12],
            },
            Value::Vector(vec![t as f32, -1.0]),
            Value::Float(0.1),
            Value::Bool(t.is_multiple_of(2)),
        ]
    }

    #[test]
    fn writes_episodes_and_metadata() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("ds");
        let mut w =
            DatasetWriter::create(&root, 5, "sim", features(), vec!["route".into()], json!({}))
                .expect("create");
        let summary = EpisodeSummary {
            kind: "insertion".into(),
            success: true,
            attempt: 0,
        };
        w.write_episode(0, &(0..3).map(step).collect::<Vec<_>>(), summary.clone())
            .expect("episode 0");
        w.write_episode(0, &(0..2).map(step).collect::<Vec<_>>(), summary.clone())
            .expect("episode 1");
        let info: Json =
            serde_json::from_slice(&std::fs::read(root.join("meta/info.json")).expect("info"))
                .expect("json");
        assert_eq!(info["total_episodes"], 2);
        assert_eq!(info["total_frames"], 5);
        assert_eq!(info["features"]["action"]["shape"], json!([2]));
        assert!(root.join("data/chunk-000/file-001.parquet").is_file());
        let stats: Json =
            serde_json::from_slice(&std::fs::read(root.join("meta/stats.json")).expect("stats"))
                .expect("json");
        assert_eq!(stats["action"]["count"], json!([5]));
        assert_eq!(stats["action"]["max"], json!([2.0, -1.0]));

        // A bad step is refused with its position, and the dataset is unchanged.
        let mut bad = (0..2).map(step).collect::<Vec<_>>();
        bad[1][1] = Value::Vector(vec![f32::NAN, 0.0]);
        let e = w
            .write_episode(0, &bad, summary)
            .expect_err("NaN")
            .to_string();
        assert!(e.contains("step 1") && e.contains("NaN"), "{e}");
        assert_eq!(w.episodes(), 2);
        assert!(!root.join("data/chunk-000/file-002.parquet").exists());

        // A second writer will not overwrite it.
        let e = DatasetWriter::create(&root, 5, "sim", features(), vec!["route".into()], json!({}))
            .err()
            .expect("not empty");
        assert!(e.to_string().contains("--resume"), "{e}");
    }

    fn summary(attempt: u64) -> EpisodeSummary {
        EpisodeSummary {
            kind: "insertion".into(),
            success: true,
            attempt,
        }
    }

    fn episode(e: usize) -> Vec<Vec<Value>> {
        (0..2 + e % 3).map(|t| step(t + e)).collect()
    }

    fn create(root: &Path) -> DatasetWriter {
        DatasetWriter::create(root, 5, "sim", features(), vec!["route".into()], json!({}))
            .expect("create")
    }

    fn resume(root: &Path) -> Result<DatasetWriter, DatasetError> {
        DatasetWriter::resume(root, 5, "sim", features(), vec!["route".into()], json!({}))
    }

    fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
        crate::contents(root).expect("readable")
    }

    /// A writer killed after any number of the renames that follow an episode's staging is
    /// completed (the episodes table was renamed) or rolled back (it was not) by `resume`;
    /// then the dataset goes on to be byte for byte the one an uninterrupted writer writes.
    #[test]
    fn resume_completes_or_rolls_back_a_killed_writer_and_continues_exactly() {
        let dir = tempfile::tempdir().expect("tempdir");
        let whole = dir.path().join("whole");
        let mut w = create(&whole);
        for e in 0..4 {
            w.set_progress(json!({"attempts": e + 1}));
            w.write_episode(0, &episode(e), summary(e as u64))
                .expect("episode");
        }
        let want = files(&whole);
        for renamed in 0..=4 {
            let root = dir.path().join(format!("killed{renamed}"));
            let mut w = create(&root);
            for e in 0..2 {
                w.set_progress(json!({"attempts": e + 1}));
                w.write_episode(0, &episode(e), summary(e as u64))
                    .expect("episode");
            }
            w.set_progress(json!({"attempts": 3}));
            let staged = w.stage_episode(0, &episode(2), summary(2)).expect("staged");
            for (tmp, path) in staged.iter().take(renamed) {
                commit(tmp, path).expect("rename");
            }
            drop(w); // killed here
            let mut w = resume(&root).expect("resume");
            let committed = renamed >= 1;
            assert_eq!(
                w.episodes(),
                if committed { 3 } else { 2 },
                "{renamed} renamed"
            );
            assert_eq!(w.last_attempt(), Some(if committed { 2 } else { 1 }));
            assert_eq!(
                w.progress(),
                &json!({"attempts": if committed { 3 } else { 2 }})
            );
            let left: Vec<_> = files(&root)
                .into_keys()
                .filter(|p| p.to_string_lossy().ends_with(PARTIAL))
                .collect();
            assert!(left.is_empty(), "{renamed} renamed: {left:?} left");
            for e in w.episodes()..4 {
                w.set_progress(json!({"attempts": e + 1}));
                w.write_episode(0, &episode(e), summary(e as u64))
                    .expect("episode");
            }
            assert!(
                files(&root) == want,
                "{renamed} renamed: the resumed dataset differs"
            );
        }
    }

    #[test]
    fn resume_refuses_what_it_cannot_continue() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("ds");
        let e = resume(&root).err().expect("nothing there").to_string();
        assert!(
            e.contains("not a dataset") && e.contains("leave out --resume"),
            "{e}"
        );
        let mut w = create(&root);
        w.write_episode(0, &episode(0), summary(0))
            .expect("episode");
        let other = vec![Feature::new(
            "action",
            FeatureKind::Vector(vec!["a".into()]),
        )];
        let e = DatasetWriter::resume(&root, 5, "sim", other, vec!["route".into()], json!({}))
            .err()
            .expect("other features")
            .to_string();
        assert!(
            e.contains("\"action\"") && e.contains("tether.command"),
            "{e}"
        );
        let e = DatasetWriter::resume(&root, 5, "sim", features(), vec!["pick".into()], json!({}))
            .err()
            .expect("other tasks")
            .to_string();
        assert!(e.contains("tasks.parquet") && e.contains("pick"), "{e}");
        let seeded = json!({"seed": 4, "command": "collect --episodes 9"});
        let e = DatasetWriter::resume(&root, 5, "sim", features(), vec!["route".into()], seeded)
            .err()
            .expect("made otherwise")
            .to_string();
        assert!(e.contains("tether.seed") && e.contains("null"), "{e}");
        std::fs::remove_file(root.join(DatasetWriter::data_file(0))).expect("rm");
        let e = resume(&root).err().expect("data lost").to_string();
        assert!(
            e.contains("file-000.parquet") && e.contains("missing"),
            "{e}"
        );
    }

    /// A dataset appears whole or not at all: what a writer killed while creating it left
    /// beside the directory does not stop the next one.
    #[test]
    fn create_builds_beside_the_directory_and_clears_a_killed_attempt() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("ds");
        let staging = staging_dir(&root);
        std::fs::create_dir_all(staging.join("meta")).expect("mkdir");
        std::fs::write(staging.join("meta/tasks.parquet.partial"), b"half").expect("junk");
        std::fs::create_dir(&root).expect("an empty directory is fine");
        let w = create(&root);
        assert_eq!(w.root(), root);
        assert!(
            !staging.exists(),
            "the killed attempt's directory is cleared"
        );
        assert!(root.join("meta/info.json").is_file() && root.join(TASKS).is_file());
        assert_eq!(resume(&root).expect("resumable").episodes(), 0);
        let e = DatasetWriter::create(
            Path::new("."),
            5,
            "sim",
            features(),
            vec!["route".into()],
            json!({}),
        )
        .err()
        .expect("no name")
        .to_string();
        assert!(e.contains("name the dataset's directory"), "{e}");
    }
}
