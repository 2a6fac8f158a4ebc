//! Not a test: one single-clip trial of a route primitive, printing the TCP in the clip frame
//! and the commanded twist every tick, for debugging a policy.
//! `cargo run --release -p tether-cable --example route_trace -- MODELS [route|route_scripted] [easy|hard] [seed]`

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tether_cable::demonstrator::cord_offset_at_clip;
use tether_cable::sim_backend::sim_of;
use tether_cable::single_clip::{clip_positions, eval_start, start_backend, task_for, CordMode};
use tether_runtime::perception::Perception;
use tether_runtime::registry::Registry;
use tether_sim::{CordShape, Scene};
use tether_skill_api::Status;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let models = PathBuf::from(a.get(1).cloned().unwrap_or_else(|| "models/route".into()));
    let name = a.get(2).cloned().unwrap_or_else(|| "route".into());
    let shape = if a.get(3).map(|s| s.as_str()) == Some("hard") {
        CordShape::Hard
    } else {
        CordShape::Easy
    };
    let seed: u64 = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(0);
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent()?.parent().map(|d| d.to_path_buf()));
    let registry = Registry::discover(&exe_dir.into_iter().collect::<Vec<_>>());
    let perception = Perception::load(&models, 2).expect("models");
    let clip = clip_positions(seed, 1).remove(0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let lay = CordMode::Laid.lay(&mut rng);
    let scene = Scene::single_clip_laid(clip.clone(), shape, &lay);
    let start = eval_start(&scene, &mut rng);
    let task = task_for(&clip, toml::Table::new()).expect("single-clip task");
    let mut b = start_backend(scene, &task, seed, start, Some(&perception)).expect("start");
    let mut p = registry.primitives[&name].entry.create("").expect("create");
    b.refresh_perception().expect("perception");
    p.start(&mut b).expect("start");
    for t in 0..50 {
        b.refresh_perception().expect("perception");
        let before = sim_of(&b).expect("simulator").tcp_pose();
        let s = p.tick(&mut b);
        b.wait_period();
        let c = sim_of(&b).expect("simulator").truth().clips[0];
        let q = c.to_local(&sim_of(&b).expect("simulator").tcp_pose().position);
        let d = sim_of(&b).expect("simulator").tcp_pose().position - before.position;
        println!(
            "{t:2} tcp clip frame ({:+.3} {:+.3} {:.3}) moved ({:+.4} {:+.4} {:+.4}) yaw err {:+.2} cord at slot {} routed {} {:?}",
            q.x, q.y, q.z, d.x, d.y, d.z, before.yaw - c.yaw,
            cord_offset_at_clip(&b).map_or("-".into(), |o| format!("{o:+.3}")),
            sim_of(&b).expect("simulator").truth().routed[0], s
        );
        if !matches!(s, Ok(Status::Running)) {
            break;
        }
    }
}
