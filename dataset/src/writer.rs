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

/// What the episodes table says about an episode beyond LeRobot's columns.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// The kind of demonstration (`insertion`, `recovery`).
    pub kind: String,
    /// Whether it ended in success.
    pub success: bool,
}

#[derive(Clone, Debug)]
struct EpisodeMeta {
    index: usize,
    task_index: usize,
    length: usize,
    from: usize,
    summary: EpisodeSummary,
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
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let tmp = tmp_path(path);
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<(), DatasetError> {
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
    std::fs::rename(&tmp, path).map_err(io(path))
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
    /// features, task descriptions and an extra `tether` entry for `meta/info.json`.
    pub fn create(
        root: &Path,
        fps: u32,
        robot_type: &str,
        features: Vec<Feature>,
        tasks: Vec<String>,
        extra: Json,
    ) -> Result<Self, DatasetError> {
        if root.exists() {
            let empty = std::fs::read_dir(root).map_err(io(root))?.next().is_none();
            if !empty {
                return Err(DatasetError::NotEmpty {
                    path: root.to_path_buf(),
                });
            }
        }
        for d in ["meta/episodes/chunk-000", "data/chunk-000"] {
            let p = root.join(d);
            std::fs::create_dir_all(&p).map_err(io(&p))?;
        }
        let stats = features
            .iter()
            .map(|f| {
                let dim = match &f.kind {
                    FeatureKind::Image { .. } => 3,
                    FeatureKind::Vector(n) => n.len(),
                    _ => 1,
                };
                (f.name.clone(), Running::new(dim))
            })
            .collect();
        let w = Self {
            root: root.to_path_buf(),
            fps,
            robot_type: robot_type.to_string(),
            features,
            tasks,
            extra,
            episodes: Vec::new(),
            total_frames: 0,
            stats,
        };
        w.write_tasks()?;
        w.write_info()?;
        Ok(w)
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
    /// in the dataset once this returns; a crash before leaves the dataset as it was.
    pub fn write_episode(
        &mut self,
        task_index: usize,
        steps: &[Vec<Value>],
        summary: EpisodeSummary,
    ) -> Result<usize, DatasetError> {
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
        write_parquet(&path, &batch)?;
        self.update_stats(steps);
        self.episodes.push(EpisodeMeta {
            index,
            task_index,
            length: n,
            from,
            summary,
        });
        self.total_frames += n;
        // Data first, then the tables that point at it: a crash in between leaves an
        // unlisted data file, never a listed episode without data.
        self.write_episodes_table()?;
        self.write_stats()?;
        self.write_info()?;
        Ok(index)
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

    fn write_episodes_table(&self) -> Result<(), DatasetError> {
        let path = self.root.join("meta/episodes/chunk-000/file-000.parquet");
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
        ];
        let batch =
            RecordBatch::try_from_iter(columns.into_iter().map(|(n, c)| (n.to_string(), c)))
                .map_err(|err| DatasetError::Parquet {
                    path: path.clone(),
                    reason: err.to_string(),
                })?;
        write_parquet(&path, &batch)
    }

    fn write_tasks(&self) -> Result<(), DatasetError> {
        let path = self.root.join("meta/tasks.parquet");
        let batch = RecordBatch::try_from_iter([
            (
                "task_index",
                Arc::new(Int64Array::from_iter_values(0..self.tasks.len() as i64)) as ArrayRef,
            ),
            (
                "task",
                Arc::new(StringArray::from_iter_values(self.tasks.iter())) as ArrayRef,
            ),
        ])
        .map_err(|e| DatasetError::Parquet {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        write_parquet(&path, &batch)
    }

    fn write_stats(&self) -> Result<(), DatasetError> {
        let mut out = serde_json::Map::new();
        for f in &self.features {
            if let Some(r) = self.stats.get(&f.name) {
                out.insert(
                    f.name.clone(),
                    r.to_json(matches!(f.kind, FeatureKind::Image { .. })),
                );
            }
        }
        let path = self.root.join("meta/stats.json");
        let text = serde_json::to_vec_pretty(&Json::Object(out)).unwrap_or_default();
        write_atomic(&path, &text)
    }

    fn write_info(&self) -> Result<(), DatasetError> {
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
        });
        let path = self.root.join("meta/info.json");
        let text = serde_json::to_vec_pretty(&info).unwrap_or_default();
        write_atomic(&path, &text)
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
        assert!(e.to_string().contains("already holds"), "{e}");
    }
}
