//! Not a test: stages clip K of sampled 3-clip layouts as `tether collect route` does, lets the
//! truth-seeing demonstrator insert, and prints the geometry beside the outcome: the angle
//! between the line from the previous clip (or the fixed end) to this clip and this clip's
//! slot axis, the same for the previous clip's axis (the cord leaves a routed clip along it),
//! the TCP in this clip's frame when the insertion starts, and where the cord crosses the
//! slot line when it ends.
//! With MODELS, the insertion is the task's `route` primitive run on those models as an
//! episode runs it (the same staged scenes: staging draws from the rng before the insertion),
//! so the learned route and its teacher can be compared scene by scene.
//! TRACE=1 prints the TCP in the clip frame at every step (the teacher's) or tick (the
//! route's) on stderr, and adds two columns: the presses (descents below 6 mm) and how far the
//! TCP ranged sideways while low (a hook sweeps across the slot, a straight draw does not).
//! STOP_AT=FILE (lines "SEED TICKS") stops the route on MODELS after that many ticks in that
//! seed's scene, to read the state there (scripts/probe_side.py).
//! SIGHT=blind: the teacher does not look where the cord crosses (no hook, no shift).
//! `cargo run --release -p tether-cable --example entry_probe -- K [n] [first_seed] [MODELS]`

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::expert::Roles;
use tether_cable::sim_backend::sim_of;
use tether_cable::stage::{StageError, Stager};
use tether_runtime::perception::Perception;
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{create_primitive, deadline_of, run_primitive, Calls};

/// A number from environment variable `name`, if set and parseable.
fn env_f64(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// Height (m) of the cord's axis at its lowest crossing of clip `k`'s slot (NaN: none).
fn lowest_crossing(sim: &tether_sim::Sim, k: usize) -> f64 {
    let clip = &sim.clips()[k];
    sim.cable()
        .x
        .windows(2)
        .filter_map(|w| clip.slot_crossing(&w[0], &w[1]))
        .fold(f64::NAN, f64::min)
}

/// Runs the task's primitive `name` once on `ctx`, as an episode runs it; with `trace`, the
/// TCP after every tick (base frame).
fn run_once(
    registry: &Registry,
    task: &tether_runtime::task::Task,
    name: &str,
    ctx: &mut tether_runtime::context::HostContext,
    trace: Option<&mut Vec<[f64; 4]>>,
    stop_after: Option<u32>,
) -> (u32, tether_runtime::outcome::Outcome) {
    let mut calls = Calls::start(deadline_of(task)).expect("plugin thread");
    let prim = create_primitive(registry, task, name, &mut calls, ctx).expect("plugin");
    let budget = stop_after.unwrap_or(task.file.budgets.ticks_per_primitive);
    let (tx, rx) = crossbeam_channel::unbounded();
    let record = trace.is_some().then_some(&tx);
    let out = run_primitive(&prim, name, budget, ctx, &mut calls, record);
    if let Some(trace) = trace {
        trace.extend(rx.try_iter().filter_map(|e| match e {
            tether_runtime::record::Event::Tick { tcp, .. } => Some(tcp),
            _ => None,
        }));
    }
    out
}

/// Presses in a path (clip frame): descents below 6 mm, each after being above 2 cm.
fn presses(path: &[tether_sim::Vec3]) -> usize {
    let mut up = true;
    let mut n = 0;
    for q in path {
        if up && q.z < 0.006 {
            n += 1;
            up = false;
        }
        if q.z > 0.02 {
            up = true;
        }
    }
    n
}

/// How far the path ranges sideways of the slot axis while below 15 mm (m): a hook sweeps
/// across the slot, a straight press and draw barely moves sideways. NaN: never that low.
fn low_span(path: &[tether_sim::Vec3]) -> f64 {
    let low: Vec<f64> = path.iter().filter(|q| q.z < 0.015).map(|q| q.y).collect();
    if low.is_empty() {
        return f64::NAN;
    }
    low.iter().copied().fold(f64::MIN, f64::max) - low.iter().copied().fold(f64::MAX, f64::min)
}

fn wrap_deg(a: f64) -> f64 {
    let d = a.to_degrees();
    (d + 180.0).rem_euclid(360.0) - 180.0
}

/// Clip `k` staged as `stage` does, but with one try of the `route` primitive on `perception`
/// inserting each clip before it.
fn stage_by(
    registry: &Registry,
    task: &tether_runtime::task::Task,
    scene: tether_sim::Scene,
    seed: u64,
    k: usize,
    perception: &Perception,
) -> Result<tether_runtime::context::HostContext, StageError> {
    let mut s = Stager::new(registry, task, scene, seed, &Roles::default())?;
    s.ctx.set_perception(Some(perception));
    let mut calls = Calls::start(deadline_of(task)).expect("plugin thread");
    let route = create_primitive(registry, task, "route", &mut calls, &mut s.ctx)?;
    let budget = task.file.budgets.ticks_per_primitive;
    s.stage_with(
        k,
        |ctx, i| {
            run_primitive(&route, "route", budget, ctx, &mut calls, None);
            sim_of(ctx).expect("simulator").truth().routed[i]
        },
        "route left the cord out",
    )
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let n: u64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let first: u64 = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent()?.parent().map(|d| d.to_path_buf()));
    let registry = Registry::discover(&exe_dir.into_iter().collect::<Vec<_>>());
    let perception = a
        .get(4)
        .map(|m| Perception::load(std::path::Path::new(m), 1).expect("models"));
    // TEMPLATE: another task file to take the tables from (a pickup variant, say).
    let template = std::env::var("TEMPLATE").unwrap_or("configs/tasks/three_clips_a.toml".into());
    let template = std::path::Path::new(&template);
    // STAGE=route: the clips before K are inserted by `route` (one try each) instead of the
    // demonstrator, as in an episode.
    let stage_by_route = std::env::var("STAGE").is_ok_and(|s| s == "route");
    // LAYOUT=FILE: that task's clips every seed (one of the Table IV layouts, say) under
    // TEMPLATE's tables, instead of a layout sampled per seed.
    let fixed_layout = std::env::var("LAYOUT")
        .ok()
        .map(|f| tether_cable::cell::load(std::path::Path::new(&f)).expect("layout file"));
    let release = std::env::var("RELEASE").is_ok_and(|v| v == "1");
    let trace = std::env::var("TRACE").is_ok_and(|v| v == "1");
    // STOP_AT=FILE (lines "SEED TICKS"): the route on MODELS is stopped after that many ticks
    // in that seed's scene, so that end_cross_y and end_tcp_y say where the cord crossed the
    // slot line and where the TCP was then (scripts/probe_side.py: the side the teacher's rule
    // would press to from the learner's own hover).
    let stop_at: std::collections::HashMap<u64, u32> = std::env::var("STOP_AT")
        .ok()
        .map(|f| std::fs::read_to_string(&f).expect("STOP_AT file"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            Some((w.next()?.parse().ok()?, w.next()?.parse().ok()?))
        })
        .collect();
    // SIGHT=blind: the teacher does not look where the cord crosses the slot line (presses
    // at its jittered aim, no hook, no shift; examples/teacher_episodes).
    let blind = std::env::var("SIGHT").is_ok_and(|v| v == "blind");
    // HOOK=always: the teacher's insertion hooks on every try (`tether collect route --hook
    // always`); staging the clips before K is the same either way.
    let hook = match std::env::var("HOOK").as_deref() {
        Ok("always") => tether_cable::demonstrator::Hook::Always,
        _ => tether_cable::demonstrator::Hook::Steep,
    };
    println!(
        "seed,clip,success,outcome,ticks,line_vs_axis_deg,line_vs_prev_axis_deg,dist_m,tcp_x,tcp_y,tcp_yaw_vs_axis_deg,end_cross_y,end_cross_z,slack_m,routed,end_tcp_x,end_tcp_y,end_tcp_z,held{}{}",
        if release { ",latched,axis_z,routed_after_release,axis_z_after" } else { "" },
        if trace { ",presses,low_y_span_mm" } else { "" }
    );
    for seed in first..first + n {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layout_seed: u64 = rng.gen();
        let task = if let Some(layout) = &fixed_layout {
            tether_cable::cell::with_layout(template, &layout.text, &layout.name)
                .expect("layout under the template's tables")
        } else {
            tether_cable::collect_selector::episode_task(template, 3, layout_seed)
                .expect("sampled task (run from the repository root)")
        };
        let mut scene = tether_cable::cell::scene(&task, seed).expect("scene");
        // CLIP_LENGTH=M: the jaws' length along the slot (m) instead of the default, to see
        // how much of a later clip's difficulty is the slot's length against the cord's bend.
        if let Some(l) = env_f64("CLIP_LENGTH") {
            scene.clip_geometry.length = l;
        }
        // SUBSTEP_MS=H: the simulator's substep (ms), as `tether eval --substep-ms` sets it.
        if let Some(ms) = env_f64("SUBSTEP_MS") {
            scene.solver.substep = ms * 1e-3;
        }
        // MARKER_EXTRA=M: every marker after the first this much further along the cord, per
        // clip before it (m): more cord between a routed clip and the next grasp.
        if let Some(e) = env_f64("MARKER_EXTRA") {
            for (i, m) in scene.cord.markers.iter_mut().enumerate() {
                m.s += e * i as f64;
            }
        }
        let anchor = scene.cord.shape.first().copied();
        let staged = match (&perception, stage_by_route) {
            (Some(p), true) => stage_by(&registry, &task, scene, seed, k, p),
            _ => tether_cable::stage::stage(
                &registry,
                &task,
                scene,
                seed,
                k,
                &Roles::default(),
                &mut rng,
            ),
        };
        let mut ctx = match staged {
            Ok(ctx) => ctx,
            Err(e) => {
                eprintln!("seed {seed}: {e}");
                continue;
            }
        };
        let (clip, prev, tcp, slack) = {
            let sim = sim_of(&ctx).expect("simulator");
            let t = sim.truth();
            let clip = t.clips[k];
            let prev = if k == 0 {
                anchor.map(|p| (p[0], p[1], None))
            } else {
                let p = t.clips[k - 1];
                Some((p.position.x, p.position.y, Some(p.yaw)))
            };
            // Cord between the previous clip's crossing (or the fixed end) and the grasp, less
            // the straight distance from there to the TCP.
            let cable = sim.cable();
            let from = if k == 0 {
                0.0
            } else {
                let p = t.clips[k - 1].position;
                cable
                    .closest_point(&tether_sim::Vec3::new(p.x, p.y, 0.004))
                    .0
            };
            let from_p = cable.point_at(from);
            let slack = t.grasp.map_or(f64::NAN, |g| {
                g.s - from - (sim.tcp_pose().position - from_p).norm()
            });
            (clip, prev, sim.tcp_pose(), slack)
        };
        let Some((px, py, pyaw)) = prev else { continue };
        let line = (clip.position.y - py).atan2(clip.position.x - px);
        let dist = ((clip.position.x - px).powi(2) + (clip.position.y - py).powi(2)).sqrt();
        let local = clip.to_local(&tcp.position);
        // TRACE=1: the TCP at every step (the teacher's) or tick (the learned route's).
        let mut path: Vec<[f64; 4]> = Vec::new();
        let (outcome, ticks) = match &perception {
            None if trace || hook != tether_cable::demonstrator::Hook::Steep || blind => {
                let demo = tether_cable::demonstrator::demonstrate_in(
                    &mut ctx,
                    k,
                    tether_cable::demonstrator::DemoKind::Insertion,
                    hook,
                    tether_cable::demonstrator::Knobs {
                        sight: if blind {
                            tether_cable::demonstrator::CordSight::Blind
                        } else {
                            tether_cable::demonstrator::CordSight::Truth
                        },
                        ..Default::default()
                    },
                    &mut rng,
                );
                path.extend(demo.steps.iter().map(|s| s.tcp));
                let ok = demo.success;
                (
                    if ok { "demo_ok" } else { "demo_failed" }.to_string(),
                    demo.steps.len() as u32,
                )
            }
            None => {
                let ok = tether_cable::demonstrator::insert(&mut ctx, k, &mut rng);
                (if ok { "demo_ok" } else { "demo_failed" }.to_string(), 0)
            }
            Some(p) => {
                ctx = ctx.with_perception(Some(p));
                let (ticks, outcome) = run_once(
                    &registry,
                    &task,
                    "route",
                    &mut ctx,
                    trace.then_some(&mut path),
                    stop_at.get(&seed).copied(),
                );
                (format!("{outcome}").replace(',', ";"), ticks)
            }
        };
        let path_columns = if trace {
            let path: Vec<_> = path
                .iter()
                .map(|p| {
                    (
                        clip.to_local(&tether_sim::Vec3::new(p[0], p[1], p[2])),
                        p[3],
                    )
                })
                .collect();
            let mut last = local;
            for (t, (q, yaw)) in path.iter().enumerate() {
                let d = (q - last) * 1e3;
                eprintln!(
                    "TRACE {seed} {t:2} at {:+.1} {:+.1} {:.1} moved {:+.1} {:+.1} {:+.1} yaw {:+.1}",
                    q.x * 1e3, q.y * 1e3, q.z * 1e3, d.x, d.y, d.z,
                    wrap_deg(yaw - clip.yaw)
                );
                last = *q;
            }
            let q: Vec<_> = path.iter().map(|(q, _)| *q).collect();
            format!(",{},{:.1}", presses(&q), low_span(&q) * 1e3)
        } else {
            String::new()
        };
        let (success, cross, routed, end) = {
            let sim = sim_of(&ctx).expect("simulator");
            let t = sim.truth();
            // Where the insertion left the TCP (clip frame) and whether it still holds the cord.
            let e = clip.to_local(&sim.tcp_pose().position);
            let end = format!(
                "{:.3},{:.3},{:.3},{}",
                e.x,
                e.y,
                e.z,
                u8::from(t.grasp.is_some())
            );
            let cross = t
                .cord
                .iter()
                .map(|p| clip.to_local(p))
                .filter(|q| q.x.abs() < 0.01)
                .min_by(|a, b| a.y.abs().total_cmp(&b.y.abs()));
            (t.routed[k], cross, format!("{:?}", t.routed), end)
        };
        // RELEASE=1: then `go_next` as an episode runs it (open, lift, and on to the next clip
        // if any): whether the clip had latched and the cord's height in the slot before it,
        // and the verdict and that height after it.
        let release = if release {
            let before = {
                let sim = sim_of(&ctx).expect("simulator");
                (sim.latched()[k], lowest_crossing(sim, k))
            };
            run_once(&registry, &task, "go_next", &mut ctx, None, None);
            let sim = sim_of(&ctx).expect("simulator");
            format!(
                ",{},{:.4},{},{:.4}",
                u8::from(before.0),
                before.1,
                u8::from(sim.truth().routed[k]),
                lowest_crossing(sim, k)
            )
        } else {
            String::new()
        };
        println!(
            "{seed},{k},{},{outcome},{ticks},{:.1},{},{dist:.3},{:.3},{:.3},{:.1},{},{},{slack:.3},\"{routed}\",{end}{release}{path_columns}",
            u8::from(success),
            wrap_deg(line - clip.yaw),
            pyaw.map_or("".to_string(), |y| format!("{:.1}", wrap_deg(line - y))),
            local.x,
            local.y,
            wrap_deg(tcp.yaw - clip.yaw),
            cross.map_or("".into(), |q| format!("{:.3}", q.y)),
            cross.map_or("".into(), |q| format!("{:.3}", q.z)),
        );
    }
}
