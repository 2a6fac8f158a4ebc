//! Not a test: works sampled 3-clip layouts clip after clip (pickup, the demonstrator's
//! insertion, go_next) and, before each pickup, prints where the clip's marker truly is and
//! how high, then how the pickup ended: for finding why pickups miss.
//! `cargo run --release -p tether-cable --example pickup_probe -- [n]` (from the repository root)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::expert::Roles;
use tether_cable::sim_backend::sim_of;
use tether_cable::stage::Stager;
use tether_runtime::registry::Registry;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: u64 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent()?.parent().map(|d| d.to_path_buf()));
    let registry = Registry::discover(&exe_dir.into_iter().collect::<Vec<_>>());
    let host = tether_cable::collect::DEFAULT_HOST;
    let path = std::path::Path::new(tether_cable::collect::DEFAULT_HOST_NAME);
    for seed in 0..n {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let task = tether_cable::collect_selector::episode_task_from(path, host, 3, rng.gen())
            .expect("sampled task");
        let scene = tether_cable::cell::scene(&task, seed).expect("scene");
        let markers: Vec<f64> = scene.cord.markers.iter().map(|m| m.s).collect();
        let mut s = Stager::new(&registry, &task, scene, seed, &Roles::default()).expect("stager");
        for (clip, &marker) in markers.iter().enumerate().take(3) {
            let sim = sim_of(&s.ctx).expect("simulator");
            let m = sim.cable().point_at(marker);
            let routed = sim.truth().routed;
            let t = sim.cable().tangent_at(marker);
            let c = sim.truth().clips[clip];
            let from_clip = c.to_local(&m);
            let r = s.pickup(clip);
            let pose = sim_of(&s.ctx).expect("simulator").tcp_pose();
            let tcp = pose.position;
            // The fingers close across the cord: their yaw should be the cord's tangent yaw
            // (modulo pi).
            let err = (pose.yaw - t.y.atan2(t.x) + std::f64::consts::FRAC_PI_2)
                .rem_euclid(std::f64::consts::PI)
                - std::f64::consts::FRAC_PI_2;
            println!(
                "seed {seed} clip {clip}: marker at ({:+.3}, {:+.3}) height {:.3}, in clip frame ({:+.3}, {:+.3}), routed {routed:?}; pickup {} (tcp {:+.3} {:+.3} {:.3}, yaw off the cord {:+.2} rad)",
                m.x,
                m.y,
                m.z,
                from_clip.x,
                from_clip.y,
                r.as_ref().map_or_else(|e| e.to_string(), |_| "held".into()),
                tcp.x,
                tcp.y,
                tcp.z,
                err
            );
            if r.is_err() || !tether_cable::demonstrator::insert(&mut s.ctx, clip, &mut rng) {
                break;
            }
            if clip < 2 && s.go_next(clip).is_err() {
                println!("  go_next missed");
                break;
            }
        }
    }
}
