//! Opening an existing dataset to continue it: a killed writer's staged files completed or
//! dropped, then the episodes, totals and exact statistics read back and checked.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, Int64Array, ListArray, RecordBatch, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value as Json;

use crate::feature::Feature;
use crate::stats::Running;
use crate::writer::{io, EpisodeMeta, EPISODES_TABLE, INFO, PARTIAL, TASKS};
use crate::{DatasetError, DatasetWriter, EpisodeSummary, CHUNK_SIZE, CODEBASE_VERSION};

/// What a dataset on disk holds, as a writer continues it.
pub(crate) struct Found {
    pub(crate) episodes: Vec<EpisodeMeta>,
    pub(crate) total_frames: usize,
    pub(crate) stats: BTreeMap<String, Running>,
    pub(crate) progress: Json,
}

fn refuse(path: &Path, reason: impl Into<String>) -> DatasetError {
    DatasetError::Resume {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Repairs and reads the dataset at `root`, which must have been written with these fps,
/// features and tasks.
pub(crate) fn open(
    root: &Path,
    fps: u32,
    features: &[Feature],
    tasks: &[String],
    extra: &Json,
) -> Result<Found, DatasetError> {
    let info_path = root.join(INFO);
    if !info_path.is_file() {
        return Err(refuse(
            root,
            "no meta/info.json: not a dataset (to start one, leave out --resume)",
        ));
    }
    let have_tasks = read_tasks(&root.join(TASKS))?;
    if have_tasks != tasks {
        return Err(refuse(
            &root.join(TASKS),
            format!("tasks {have_tasks:?}, this collection's {tasks:?}: resume with the options the dataset was started with (its info.json's tether.command)"),
        ));
    }

    let table = root.join(EPISODES_TABLE);
    let listed = if table.is_file() {
        read_episodes(&table, tasks)?
    } else {
        Vec::new()
    };
    repair(root, listed.len())?;

    let info: Json = serde_json::from_slice(&std::fs::read(&info_path).map_err(io(&info_path))?)
        .map_err(|e| refuse(&info_path, format!("not JSON: {e}")))?;
    if info["codebase_version"] != CODEBASE_VERSION {
        return Err(refuse(
            &info_path,
            format!(
                "layout {} is not {CODEBASE_VERSION}",
                info["codebase_version"]
            ),
        ));
    }
    if info["fps"] != fps {
        return Err(refuse(
            &info_path,
            format!("recorded at {} fps, this collection at {fps}", info["fps"]),
        ));
    }
    let hint =
        "resume with the options the dataset was started with (its info.json's tether.command)";
    for f in features {
        let found = &info["features"][&f.name];
        if *found != f.info() {
            return Err(refuse(
                &info_path,
                format!(
                    "feature {:?} is {found} there but {} in this collection: {hint}",
                    f.name,
                    f.info()
                ),
            ));
        }
    }
    // How the data is made must not change midway; only the command (it names the episode
    // count) may.
    let differ: Vec<&String> = match (info["tether"].as_object(), extra.as_object()) {
        (Some(had), Some(now)) => had
            .keys()
            .chain(now.keys())
            .filter(|k| *k != "command" && had.get(*k) != now.get(*k))
            .collect(),
        _ if info["tether"] == *extra => Vec::new(),
        _ => {
            return Err(refuse(
                &info_path,
                format!("its tether entry differs from this collection's: {hint}"),
            ))
        }
    };
    if let Some(k) = differ.first() {
        return Err(refuse(
            &info_path,
            format!(
                "tether.{k} is {} there but {} in this collection: {hint}",
                info["tether"][k.as_str()],
                extra[k.as_str()]
            ),
        ));
    }
    let standard = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ];
    if let Some(found) = info["features"].as_object() {
        let extra: Vec<&String> = found
            .keys()
            .filter(|k| !standard.contains(&k.as_str()) && !features.iter().any(|f| f.name == **k))
            .collect();
        if !extra.is_empty() {
            return Err(refuse(
                &info_path,
                format!("features {extra:?} are there but not in this collection: {hint}"),
            ));
        }
    }
    let mut from = 0;
    for (i, e) in listed.iter().enumerate() {
        if e.index != i || e.from != from {
            return Err(refuse(
                &table,
                format!(
                    "episode {} at row {i} starting at step {} (expected {i} at {from}): the table was changed by hand",
                    e.index, e.from
                ),
            ));
        }
        let data = root.join(DatasetWriter::data_file(i));
        if !data.is_file() {
            return Err(refuse(
                &data,
                format!("the data of listed episode {i} is missing: restore it or collect anew"),
            ));
        }
        from += e.length;
    }
    if info["total_episodes"] != listed.len() || info["total_frames"] != from {
        return Err(refuse(
            &info_path,
            format!(
                "totals {} episodes / {} steps, the episodes table {} / {from}",
                info["total_episodes"],
                info["total_frames"],
                listed.len()
            ),
        ));
    }
    let mut stats = BTreeMap::new();
    for f in features {
        let state = &info["tether_resume"]["stats"][&f.name];
        let r = Running::from_state(state, f.stats_dim())
            .filter(|r| r.count() == from as u64)
            .ok_or_else(|| {
                refuse(
                    &info_path,
                    format!(
                        "no exact statistics of {:?} to continue from (written by an older tether?): collect anew",
                        f.name
                    ),
                )
            })?;
        stats.insert(f.name.clone(), r);
    }
    Ok(Found {
        episodes: listed,
        total_frames: from,
        stats,
        progress: info["tether_resume"]["progress"].clone(),
    })
}

/// Completes or drops the files a killed writer left staged. The rename of the episodes
/// table is the commit: if it happened, the staged data file is that of the last listed
/// episode and every staged file belongs with it; if not, it is that of the next one and
/// none does.
fn repair(root: &Path, listed: usize) -> Result<(), DatasetError> {
    let mut staged = Vec::new();
    for dir in ["meta", "data"] {
        find_staged(&root.join(dir), &mut staged)?;
    }
    if staged.is_empty() {
        return Ok(());
    }
    let data_root = root.join("data");
    let mut data_episodes = Vec::new();
    for p in &staged {
        if let Ok(rel) = p.strip_prefix(&data_root) {
            data_episodes.push(
                data_episode(rel).ok_or_else(|| {
                    refuse(p, "a staged file that is no episode's data: remove it")
                })?,
            );
        }
    }
    let committed = match data_episodes.as_slice() {
        [] => true,
        [i] if i + 1 == listed => true,
        [i] if *i == listed => false,
        other => {
            return Err(refuse(
                root,
                format!(
                    "staged data of episodes {other:?} with {listed} listed: changed by hand or by two writers at once; restore it or collect anew"
                ),
            ))
        }
    };
    for p in staged {
        if committed {
            let name = p.to_string_lossy();
            let done = PathBuf::from(name.strip_suffix(PARTIAL).unwrap_or(&name));
            std::fs::rename(&p, &done).map_err(io(&done))?;
        } else {
            std::fs::remove_file(&p).map_err(io(&p))?;
        }
    }
    Ok(())
}

fn find_staged(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), DatasetError> {
    if !dir.is_dir() {
        return Ok(());
    }
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let p = entry.map_err(io(dir))?.path();
        if p.is_dir() {
            find_staged(&p, out)?;
        } else if p.to_string_lossy().ends_with(PARTIAL) {
            out.push(p);
        }
    }
    Ok(())
}

/// The episode of `chunk-CCC/file-FFF.parquet.partial`.
fn data_episode(rel: &Path) -> Option<usize> {
    let mut parts = rel.iter().map(|c| c.to_str());
    let chunk: usize = parts.next()??.strip_prefix("chunk-")?.parse().ok()?;
    let file: usize = parts
        .next()??
        .strip_prefix("file-")?
        .strip_suffix(".parquet.partial")?
        .parse()
        .ok()?;
    (parts.next().is_none() && file < CHUNK_SIZE).then_some(chunk * CHUNK_SIZE + file)
}

fn read_batches(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let pq = |e: String| DatasetError::Parquet {
        path: path.to_path_buf(),
        reason: e,
    };
    let file = File::open(path).map_err(io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| pq(e.to_string()))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| pq(e.to_string()))
}

fn column<'a, T: 'static>(
    b: &'a RecordBatch,
    name: &str,
    path: &Path,
) -> Result<&'a T, DatasetError> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| {
            refuse(
                path,
                format!("no column {name:?} of the expected type (written by an older tether?): collect anew"),
            )
        })
}

fn read_tasks(path: &Path) -> Result<Vec<String>, DatasetError> {
    let mut out = Vec::new();
    for b in read_batches(path)? {
        let t = column::<StringArray>(&b, "task", path)?;
        out.extend(t.iter().map(|s| s.unwrap_or_default().to_string()));
    }
    Ok(out)
}

fn read_episodes(path: &Path, tasks: &[String]) -> Result<Vec<EpisodeMeta>, DatasetError> {
    let mut out = Vec::new();
    for b in read_batches(path)? {
        let index = column::<Int64Array>(&b, "episode_index", path)?;
        let length = column::<Int64Array>(&b, "length", path)?;
        let from = column::<Int64Array>(&b, "dataset_from_index", path)?;
        let task = column::<ListArray>(&b, "tasks", path)?;
        let kind = column::<StringArray>(&b, "tether/kind", path)?;
        let success = column::<BooleanArray>(&b, "tether/success", path)?;
        let attempt = column::<Int64Array>(&b, "tether/attempt", path)?;
        for r in 0..b.num_rows() {
            let names = task.value(r);
            let name = names
                .as_any()
                .downcast_ref::<StringArray>()
                .filter(|n| n.len() == 1)
                .map(|n| n.value(0).to_string())
                .unwrap_or_default();
            let task_index = tasks.iter().position(|t| *t == name).ok_or_else(|| {
                refuse(
                    path,
                    format!("row {r}: task {name:?} is not one of {tasks:?}"),
                )
            })?;
            let count = |v: i64| {
                usize::try_from(v).map_err(|_| refuse(path, format!("row {r}: negative count {v}")))
            };
            out.push(EpisodeMeta {
                index: count(index.value(r))?,
                task_index,
                length: count(length.value(r))?,
                from: count(from.value(r))?,
                summary: EpisodeSummary {
                    kind: kind.value(r).to_string(),
                    success: success.value(r),
                    attempt: attempt.value(r) as u64,
                },
            });
        }
    }
    Ok(out)
}
