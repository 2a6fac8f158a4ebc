//! `tether bench`: the learned route tick measured piece by piece, with PyTorch eager run on
//! the same architecture in the same invocation for the ratio.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tether_inference::{batch_frames, Frame, InferenceError, NamedTensor};
use tether_sim::{ClipSpec, CordShape, Scene};
use tether_skill_api::host::HostHardware;

use crate::single_clip::{start_backend, task_for};
use tether_runtime::context::HostContext;
use tether_runtime::perception::{frame_views, Perception};
use tether_runtime::registry::Registry;
use tether_runtime::safety::{check_twist, gripper_to_base};
use tether_runtime::scheduler::Calls;
use tether_runtime::task::Task;
use tether_skill_api::TaskInfo;

fn median_ms(mut f: impl FnMut(), iters: u32) -> f64 {
    for _ in 0..3 {
        f();
    }
    let mut t: Vec<f64> = (0..iters.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// PyTorch eager's median encoder latency (ms) for `config` at `batch`, or why not.
fn pytorch_ms(config: &str, threads: usize, batch: usize, iters: u32) -> Result<f64, String> {
    let training = Path::new(env!("CARGO_MANIFEST_DIR")).join("../training");
    let out = tether_inference::python::tether_train(&training)
        .args(["bench", "--config", config])
        .args([
            "--threads",
            &threads.to_string(),
            "--batch",
            &batch.to_string(),
        ])
        .args(["--iters", &iters.to_string()])
        .output()
        .map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr)
            .lines()
            .last()
            .unwrap_or("")
            .to_string());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| format!("{e}: {line}"))?;
    v["median_ms"]
        .as_f64()
        .ok_or_else(|| format!("no median_ms in {line}"))
}

/// Measures the route tick with the models in `dir`; returns the printed report.
pub fn route_tick(
    dir: &Path,
    iters: u32,
    threads: usize,
) -> Result<String, crate::single_clip::ProtocolError> {
    let perception = Perception::load(dir, threads)?;
    let store = perception.store().clone();
    let enc = store
        .encoder()
        .cloned()
        .ok_or_else(|| InferenceError::Manifest {
            path: dir.to_path_buf(),
            reason: "no encoder among the models".into(),
        })?;
    let head = store.get("route_head")?.clone();
    let spec = enc
        .manifest
        .image
        .clone()
        .ok_or_else(|| InferenceError::Manifest {
            path: enc.manifest_path.clone(),
            reason: "the encoder has no [image] table".into(),
        })?;
    let cams = spec.cameras.clone();
    let clip = ClipSpec {
        x: 0.0,
        y: 0.0,
        yaw: 0.3,
    };
    let scene = Scene::single_clip(clip.clone(), CordShape::Easy);
    let start = crate::single_clip::route_start_centre(&scene, 0);
    let task = task_for(&clip, toml::Table::new())?;
    let mut backend = start_backend(scene, &task, 1, start, Some(&perception))?;
    let frames: Vec<_> = cams
        .iter()
        .filter_map(|c| backend.capture(c).ok())
        .collect();
    let views = frame_views(&frames);
    let input = enc.manifest.inputs[0].name.clone();
    let one = |v: &[Frame<'_>]| -> Result<Vec<NamedTensor>, InferenceError> {
        enc.run(&[batch_frames(enc.name(), &input, &spec, v)?])
    };
    let feats = one(&views)?;
    let dim = feats[0].shape[1];
    let mut head_in: Vec<NamedTensor> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| NamedTensor {
            name: format!("features_{c}"),
            shape: vec![1, dim],
            data: feats[0].data[i * dim as usize..(i + 1) * dim as usize].to_vec(),
        })
        .collect();
    head_in.push(NamedTensor {
        name: "z".into(),
        shape: vec![1, 1],
        data: vec![0.05],
    });

    let per_frame = median_ms(
        || {
            let _ = one(&views[..1]);
        },
        iters,
    );
    let separate = median_ms(
        || {
            for v in &views {
                let _ = one(std::slice::from_ref(v));
            }
        },
        iters,
    );
    let batched = median_ms(
        || {
            let _ = one(&views);
        },
        iters,
    );
    let head_ms = median_ms(
        || {
            let _ = head.run(&head_in);
        },
        iters,
    );
    let limits = task.file.limits.clone();
    let ws = task.file.workspace.clone();
    let tick = median_ms(
        || {
            let fr: Vec<_> = cams
                .iter()
                .filter_map(|c| backend.capture(c).ok())
                .collect();
            let v = frame_views(&fr);
            let _ = one(&v);
            let _ = head.run(&head_in);
            let tcp = backend.tcp_pose().to_isometry();
            let (lin, w) = gripper_to_base(&tcp, [0.01, 0.0, -0.01, 0.1]);
            let _ = check_twist(lin, w, [0.0, 0.0, 0.1], 0.2, 2.0, &limits, &ws);
        },
        iters,
    );
    let config = enc.manifest.model.config.clone();
    let torch1 = pytorch_ms(&config, threads, 1, iters);
    let torch_n = pytorch_ms(&config, threads, cams.len(), iters);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "route tick, models {} (config {config:?}), {threads} threads, median of {iters}",
        dir.display()
    );
    let _ = writeln!(
        s,
        "  encoder, 1 frame (ort):                 {per_frame:8.2} ms"
    );
    match &torch1 {
        Ok(t) => {
            let _ = writeln!(
                s,
                "  encoder, 1 frame (PyTorch eager):       {t:8.2} ms   ort {:.2}x faster",
                t / per_frame
            );
        }
        Err(e) => {
            let _ = writeln!(
                s,
                "  encoder, 1 frame (PyTorch eager):       unavailable: {e}"
            );
        }
    }
    let _ = writeln!(
        s,
        "  encoder, {} frames one call each (ort):  {separate:8.2} ms",
        cams.len()
    );
    let _ = writeln!(
        s,
        "  encoder, {} frames batched (ort):        {batched:8.2} ms   {:.2}x vs one call each",
        cams.len(),
        separate / batched
    );
    if let Ok(t) = &torch_n {
        let _ = writeln!(
            s,
            "  encoder, {} frames batched (PyTorch):    {t:8.2} ms",
            cams.len()
        );
    }
    if let Ok(t1) = &torch1 {
        let _ = writeln!(
            s,
            "  per frame, PyTorch batch 1 vs ort batched: {:.2}x",
            t1 / (batched / cams.len() as f64)
        );
    }
    let _ = writeln!(
        s,
        "  head (ort):                             {head_ms:8.3} ms"
    );
    let _ = writeln!(
        s,
        "  route tick (render {} + encode + head + safety): {tick:.2} ms (target < 20 ms)",
        cams.len()
    );
    Ok(s)
}

/// One selector's decision latency, measured through the host as an episode makes it.
struct DecisionTimes {
    /// Median and 90th percentile of blackboard refresh + decide (ms).
    median: f64,
    p90: f64,
    /// What it chose the last time (a sanity line: the head ran).
    last: String,
}

/// Times `iters` decisions of the selector `name` on `task` (seed 0): every iteration moves
/// the simulator's clock by one control tick (so the cameras show a new frame, untimed), then
/// times the host's blackboard refresh (capture and encode every camera a loaded model needs)
/// and the selector's `decide` through the plugin ABI on the plugin thread.
fn time_decisions(
    registry: &Registry,
    task: &Task,
    name: &str,
    perception: Option<&Perception>,
    iters: u32,
) -> Result<DecisionTimes, String> {
    let entry = registry
        .selectors
        .get(name)
        .ok_or_else(|| format!("no selector {name:?} is loaded; `tether plugins` lists what is"))?
        .entry;
    let mut ctx = HostContext::new(Box::new(crate::cell::sim_hardware(task, 0)?), task, 0);
    ctx = ctx.with_perception(perception);
    let selector = entry
        .create(&task.selector_config(name).to_string())
        .map_err(|e| format!("selector {name}: {e}"))?;
    let clips: Vec<_> = (0..HostHardware::clip_count(&ctx))
        .filter_map(|i| HostHardware::clip(&ctx, i))
        .collect();
    let count = clips.len();
    let info = TaskInfo {
        name: task.name.clone(),
        clips,
    };
    let selector = Arc::new(Mutex::new(selector));
    let mut calls = Calls::start(Duration::from_secs(10)).map_err(|e| e.to_string())?;
    let history: Vec<String> = vec!["pickup".into(), "route".into()];
    let mut times = Vec::new();
    let mut last = String::new();
    for i in 0..iters + 3 {
        // Untimed: a new frame, and a fresh episode (a selector's per-clip budget would
        // otherwise end its decisions with go_next before the head runs).
        let now = ctx.now();
        ctx.wait_until(now + 0.01);
        tether_runtime::watchdog::lock(&selector)
            .reset(&info)
            .map_err(|e| format!("selector {name} reset: {e}"))?;
        let t = Instant::now();
        ctx.refresh_perception().map_err(|e| e.to_string())?;
        let z = HostHardware::tcp_pose(&ctx).position[2];
        let (s, h) = (selector.clone(), history.clone());
        let d = calls
            .call(&mut ctx, move |hw| {
                tether_runtime::watchdog::lock(&s).decide(0, count, &h, z, hw)
            })
            .map_err(|e| format!("selector {name}: {e}"))?
            .map_err(|e| format!("selector {name}: {e}"))?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        // The first few warm the caches and the plugin thread.
        if i >= 3 {
            times.push(ms);
        }
        last = format!("{d:?}");
    }
    times.sort_by(|a, b| a.total_cmp(b));
    Ok(DecisionTimes {
        median: times[times.len() / 2],
        p90: times[(times.len() * 9 / 10).min(times.len() - 1)],
        last,
    })
}

/// Decision latency of each selector in `selectors` on `task` with the models in `dir`, side by
/// side in one run; returns the printed report.
pub fn selector_decisions(
    registry: &Registry,
    task: &Task,
    selectors: &[String],
    dir: &Path,
    iters: u32,
    threads: usize,
) -> Result<String, String> {
    let perception = Perception::load(dir, threads).map_err(|e| e.to_string())?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "selector decisions on {} (seed 0), models {}, {threads} threads, {iters} decisions each \
         (blackboard refresh: capture + encode of {}; then decide through the plugin ABI)",
        task.name,
        dir.display(),
        perception
            .store()
            .encoders()
            .flat_map(|e| e.manifest.image.iter().flat_map(|i| i.cameras.clone()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut first: Option<f64> = None;
    for name in selectors {
        let t = time_decisions(registry, task, name, Some(&perception), iters)?;
        let ratio = match first {
            Some(f) => format!("   {:.2}x the first", t.median / f),
            None => String::new(),
        };
        first.get_or_insert(t.median);
        let _ = writeln!(
            s,
            "  {name:<16} median {:7.2} ms   p90 {:7.2} ms{ratio}   (last: {})",
            t.median, t.p90, t.last
        );
    }
    // Without models the state machine's decision needs no blackboard at all.
    for name in selectors.iter().filter(|n| n.as_str() == "state_machine") {
        let t = time_decisions(registry, task, name, None, iters)?;
        let _ = writeln!(
            s,
            "  {name:<16} median {:7.2} ms   p90 {:7.2} ms   without models (nothing to encode)",
            t.median, t.p90
        );
    }
    Ok(s)
}
