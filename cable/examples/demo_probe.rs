//! Not a test: success of the simulated demonstrator by kind and cord shape, for tuning.
//! `cargo run --release -p tether-cable --example demo_probe -- 40 [centre]`

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::demonstrator::{demonstrate, DemoKind};
use tether_cable::single_clip::{start_backend, task_for};
use tether_sim::{CordShape, Scene};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let centre = args.iter().any(|a| a == "centre");
    for kind in [DemoKind::Insertion, DemoKind::Recovery] {
        for shape in [CordShape::Easy, CordShape::Hard] {
            let (mut ok, mut steps) = (0, 0);
            for i in 0..n {
                let mut rng = ChaCha8Rng::seed_from_u64(1000 + i);
                let clip = Scene::sample_single_clip_pose(&mut rng);
                // Laid anew, as `tether collect route` lays it.
                let lay = tether_cable::single_clip::CordMode::Laid.lay(&mut rng);
                let scene = Scene::single_clip_laid(clip.clone(), shape, &lay);
                let mut start = if centre {
                    tether_cable::single_clip::route_start_centre(&scene, 0)
                } else {
                    tether_cable::single_clip::sample_route_start(&scene, 0, &mut rng)
                };
                if !centre {
                    start.yaw += rng.gen_range(-0.2..0.2);
                }
                let task = task_for(&clip, toml::Table::new()).expect("single-clip task");
                let Ok(mut b) = start_backend(scene, &task, i, start, None) else {
                    continue;
                };
                let d = demonstrate(&mut b, 0, kind, Default::default(), &mut rng);
                if args.iter().any(|a| a == "why") && !d.success {
                    let t = tether_cable::sim_backend::sim_of(&b)
                        .expect("simulator")
                        .truth();
                    let c = t.clips[0];
                    let tcp = c.to_local(
                        &tether_cable::sim_backend::sim_of(&b)
                            .expect("simulator")
                            .tcp_pose()
                            .position,
                    );
                    println!("  fail {shape:?} {i}: cord offset {:?} behind {} tcp ({:.3},{:.3},{:.3}) steps {}",
                        tether_cable::demonstrator::cord_offset_at_clip(&b), t.behind[0], tcp.x, tcp.y, tcp.z, d.steps.len());
                }
                ok += d.success as u32;
                steps += d.steps.len();
            }
            println!(
                "{kind:?} {shape:?}: {ok}/{n}, {:.1} steps",
                steps as f64 / n as f64
            );
        }
    }
}
