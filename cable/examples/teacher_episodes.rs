//! Not a test: the bound of a perfect imitation of the route. Runs whole episodes of task files
//! as `tether eval --selectors expert` runs them (the same scenes and trial seeds, the task's
//! budgets: at most `primitives_per_clip` primitives on a clip, `primitives_per_episode` in
//! all), with the simulated expert choosing every primitive, but with the truth-seeing
//! demonstrator that taught the learned route (`demonstrator::insert_in`, within the 50 steps
//! a call of the `route` plugin gets, `STEPS` to change) in place of the `route` plugin. `pickup`, `perturb` and `go_next`
//! are the task's plugins.
//! Prints one CSV line per trial: task, seed, routed, the clip it ended on, why, primitives,
//! and by clip how many of the demonstrator's insertions right after a pickup routed it.
//! FRAME=estimate: the demonstrator aims in the clip estimates the host hands to primitives
//! (the task's `[estimation]` error) instead of the true clip poses.
//! SIGHT=blind | noisy:SIGMA | fixed:OFFSET | random:OFFSET: the demonstrator does not see
//! where the cord crosses the slot line, sees it with a Gaussian error of SIGMA m, takes it to
//! be OFFSET m to +y every time, or OFFSET m to a side drawn at random at each look.
//! SIDE_PER=call (with SIGHT=random): the side is drawn once per call and held over its tries.
//! SUBSTEP_MS=H sets the simulator's substep (ms), as `tether eval --substep-ms` does.
//! WIGGLES=N: the small moves about the press point after a draw that left the cord out
//! (default 3; 0 measures what they add).
//! PRESS_X=M, RETRY_CLOSER=M: where the first try presses past the clip and how much closer
//! each retry presses (defaults 0.028 and 0.003 m).
//! PRESS_WITHIN=M: how close to its 3 mm depth the press comes before the draw begins
//! (default 0.005 m).
//! `cargo run --release -p tether-cable --example teacher_episodes -- HOST_TABLES|- TRIALS SEED TASK...`

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::demonstrator::{ClipFrame, CordSight, Knobs};
use tether_cable::expert::{Expert, Roles, Seen};
use tether_cable::stage::Stager;
use tether_runtime::outcome::Outcome;
use tether_runtime::registry::Registry;

/// How one episode ended: routed, the clip it ended on, why.
fn episode(
    registry: &Registry,
    task: &tether_runtime::task::Task,
    seed: u64,
    knobs: Knobs,
    per_call: bool,
    routes: &mut [[u32; 2]; 3],
) -> (bool, usize, String, u32) {
    let scene = tether_cable::cell::scene(task, seed).expect("scene");
    let clips = scene.clips.len();
    let roles = Roles::default();
    let mut s = Stager::new(registry, task, scene, seed, &roles).expect("stager");
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7eac);
    let budgets = task.file.budgets.clone();
    let ticks = budgets.ticks_per_primitive;
    let mut expert = Expert::new(roles.clone());
    let mut runs = 0;
    for clip in 0..clips {
        s.ctx.set_current_clip(clip);
        let mut last: Option<(String, Outcome)> = None;
        let mut after_pickup = false;
        for per_clip in 0.. {
            if per_clip >= budgets.primitives_per_clip || runs >= budgets.primitives_per_episode {
                return (false, clip, "budget".into(), runs);
            }
            let routed = |s: &Stager| {
                s.ctx
                    .judge()
                    .and_then(|r| r.get(clip).copied())
                    .unwrap_or(false)
            };
            let seen = Seen {
                routed: routed(&s),
                holding: s.ctx.backend().holding(),
            };
            let pick = expert.choose(clip, last.as_ref().map(|(n, o)| (n.as_str(), o)), seen);
            runs += 1;
            let outcome = if pick == roles.pickup {
                match s.pickup(clip) {
                    Ok(()) => Outcome::Succeeded,
                    Err(e) => Outcome::Failed {
                        reason: e.to_string(),
                    },
                }
            } else if pick == roles.route {
                // A side drawn once per call and held over the call's tries: what a route
                // plugin drawing its hook's side per call would do.
                let sight = match knobs.sight {
                    CordSight::RandomSide(c) if per_call => {
                        CordSight::Fixed(if rng.gen_bool(0.5) { c } else { -c })
                    }
                    other => other,
                };
                let knobs = Knobs { sight, ..knobs };
                let ok = tether_cable::demonstrator::insert_in(&mut s.ctx, clip, knobs, &mut rng);
                if let Some(r) = routes.get_mut(clip).filter(|_| after_pickup) {
                    r[0] += 1;
                    r[1] += u32::from(routed(&s));
                }
                if ok {
                    Outcome::Succeeded
                } else {
                    Outcome::Failed {
                        reason: "not in".into(),
                    }
                }
            } else if pick == roles.perturb {
                s.run_until(registry, task, &pick, ticks, &mut |_| false)
                    .expect("perturb plugin")
                    .1
            } else {
                // go_next: only chosen with the clip routed; ends the episode at the last clip.
                if let Err(e) = s.go_next(clip) {
                    return (false, clip, format!("go_next: {e}"), runs);
                }
                break;
            };
            after_pickup = pick == roles.pickup && outcome.succeeded();
            last = Some((pick, outcome));
        }
    }
    let all = s
        .ctx
        .judge()
        .is_some_and(|r| r.iter().take(clips).all(|&b| b));
    (
        all,
        clips - 1,
        if all { "" } else { "clip_lost" }.into(),
        runs,
    )
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: teacher_episodes HOST_TABLES TRIALS SEED TASK...");
        std::process::exit(2);
    }
    let host = std::path::Path::new(&a[1]);
    let trials: u64 = a[2].parse().expect("TRIALS");
    let first: u64 = a[3].parse().expect("SEED");
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent()?.parent().map(|d| d.to_path_buf()));
    let registry = Registry::discover(&exe_dir.into_iter().collect::<Vec<_>>());
    let frame = match std::env::var("FRAME").as_deref() {
        Ok("estimate") => ClipFrame::Estimate,
        _ => ClipFrame::Truth,
    };
    let sight = match std::env::var("SIGHT").as_deref() {
        Ok("blind") => CordSight::Blind,
        Ok(v) if v.starts_with("random:") => {
            CordSight::RandomSide(v["random:".len()..].parse().expect("SIGHT=random:OFFSET_M"))
        }
        Ok(v) if v.starts_with("fixed:") => {
            CordSight::Fixed(v["fixed:".len()..].parse().expect("SIGHT=fixed:OFFSET_M"))
        }
        Ok(v) if v.starts_with("noisy:") => {
            CordSight::Noisy(v["noisy:".len()..].parse().expect("SIGHT=noisy:SIGMA_M"))
        }
        _ => CordSight::Truth,
    };
    let per_call = std::env::var("SIDE_PER").is_ok_and(|v| v == "call");
    // STEPS=N: the demonstrator's steps per call (default 50, the `route` plugin's
    // `max_ticks`: the same time per call the learned route gets).
    let max_steps = std::env::var("STEPS")
        .ok()
        .map(|v| v.parse().expect("STEPS=N"))
        .unwrap_or(50);
    let mut knobs = Knobs {
        frame,
        sight,
        max_steps,
        ..Knobs::default()
    };
    if let Ok(v) = std::env::var("WIGGLES") {
        knobs.wiggles = v.parse().expect("WIGGLES=N");
    }
    // PRESS_X=M, RETRY_CLOSER=M: where the first try presses past the clip, and how much
    // closer each retry does (m; defaults 0.028 and 0.003).
    if let Ok(v) = std::env::var("PRESS_X") {
        knobs.press_x = v.parse().expect("PRESS_X=METRES");
    }
    if let Ok(v) = std::env::var("RETRY_CLOSER") {
        knobs.retry_closer = v.parse().expect("RETRY_CLOSER=METRES");
    }
    if let Ok(v) = std::env::var("PRESS_WITHIN") {
        knobs.press_within = v.parse().expect("PRESS_WITHIN=METRES");
    }
    let substep = std::env::var("SUBSTEP_MS")
        .ok()
        .and_then(|v| v.parse().ok());
    println!("task,seed,routed,clip,why,primitives,route_after_pickup_by_clip");
    let mut routes = [[0u32; 2]; 3];
    let mut routed = 0;
    let mut n = 0;
    for path in &a[4..] {
        let layout = tether_cable::cell::load(std::path::Path::new(path)).expect("task file");
        // HOST_TABLES "-": each task file's own tables (as `tether eval` without
        // `--host-tables`).
        let mut task = if a[1] == "-" {
            layout
        } else {
            tether_cable::cell::with_layout(host, &layout.text, &layout.name)
                .expect("layout under the host tables")
        };
        if let Some(ms) = substep {
            tether_cable::cell::set_substep_ms(&mut task, ms);
        }
        for seed in first..first + trials {
            let mut mine = [[0u32; 2]; 3];
            let (ok, clip, why, runs) = episode(&registry, &task, seed, knobs, per_call, &mut mine);
            let tries: Vec<String> = mine.iter().map(|[t, s]| format!("{s}/{t}")).collect();
            println!("{path},{seed},{ok},{clip},{why},{runs},{}", tries.join(" "));
            for (r, m) in routes.iter_mut().zip(mine) {
                r[0] += m[0];
                r[1] += m[1];
            }
            routed += u32::from(ok);
            n += 1;
        }
    }
    eprintln!(
        "routed {routed}/{n}; teacher's route right after pickup, by clip: {}",
        routes
            .iter()
            .map(|[t, s]| format!("{s}/{t}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}
