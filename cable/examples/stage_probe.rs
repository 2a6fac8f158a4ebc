//! Not a test: stages clip K of sampled 3-clip layouts and prints how much cord lies between
//! the last routed clip (or the fixed end) and the grasp, against the straight distance.
//! `cargo run --release -p tether-cable --example stage_probe -- K [n]`

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::expert::Roles;
use tether_cable::sim_backend::sim_of;
use tether_runtime::registry::Registry;
use tether_sim::Vec3;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let k: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let n: u64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(8);
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent()?.parent().map(|d| d.to_path_buf()));
    let registry = Registry::discover(&exe_dir.into_iter().collect::<Vec<_>>());
    let template = std::path::Path::new("configs/tasks/three_clips_a.toml");
    for seed in 0..n {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let task = tether_cable::collect_selector::episode_task(template, 3, rng.gen())
            .expect("sampled task (run from the repository root)");
        let scene = tether_cable::cell::scene(&task, seed).expect("scene");
        let markers: Vec<f64> = scene.cord.markers.iter().map(|m| m.s).collect();
        match tether_cable::stage::stage(
            &registry,
            &task,
            scene,
            seed,
            k,
            &Roles::default(),
            &mut rng,
        ) {
            Ok(mut ctx) => {
                let demo = tether_cable::demonstrator::demonstrate(
                    &mut ctx,
                    k,
                    tether_cable::demonstrator::DemoKind::Insertion,
                    Default::default(),
                    &mut rng,
                );
                let sim = sim_of(&ctx).expect("simulator");
                let c = sim.truth().clips[k];
                let near: Vec<String> = sim
                    .truth()
                    .cord
                    .iter()
                    .map(|p| c.to_local(p))
                    .filter(|q| q.x.abs() < 0.012)
                    .map(|q| format!("({:+.3},{:+.3},{:.3})", q.x, q.y, q.z))
                    .collect();
                println!("  demo success {} steps {} routed {:?} behind {:?}; cord at clip {k} (clip frame): {}", demo.success, demo.steps.len(), sim.truth().routed, sim.truth().behind, near.join(" "));
                let t = sim.truth();
                let cable = sim.cable();
                // Where the cord crosses each routed clip (arc length).
                let at: Vec<f64> = t
                    .clips
                    .iter()
                    .map(|c| {
                        cable
                            .closest_point(&Vec3::new(c.position.x, c.position.y, 0.004))
                            .0
                    })
                    .collect();
                let g = t.grasp.map(|g| g.s).unwrap_or(f64::NAN);
                let tcp = sim.tcp_pose().position;
                let from = if k == 0 {
                    t.cord[0]
                } else {
                    let c = t.clips[k - 1].position;
                    Vec3::new(c.x, c.y, 0.004)
                };
                let from_s = if k == 0 { 0.0 } else { at[k - 1] };
                let straight = (tcp - from).norm();
                println!(
                    "seed {seed}: markers {:?} clip crossings {:?} grasp s {g:.3}; cord from {} to grasp {:.3} m, straight {straight:.3} m, slack {:+.3}",
                    markers.iter().map(|m| format!("{m:.3}")).collect::<Vec<_>>(),
                    at.iter().map(|m| format!("{m:.3}")).collect::<Vec<_>>(),
                    if k == 0 { "anchor".to_string() } else { format!("clip {}", k - 1) },
                    g - from_s,
                    g - from_s - straight
                );
            }
            Err(e) => println!("seed {seed}: {e}"),
        }
    }
}
