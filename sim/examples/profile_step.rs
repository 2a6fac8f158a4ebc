//! Steps the default 3-clip task with the cord grasped and moving, for profilers:
//! `cargo run -p tether-sim --release --example profile_step -- SECONDS`.

use rand::SeedableRng;
use tether_sim::{Scene, Sim, Twist4};

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let scene = Scene::sample_layout(3, &mut rng).with_grasp_at(0.4);
    let mut sim = Sim::new(scene, 7).expect("scene");
    let start = std::time::Instant::now();
    let mut k = 0u64;
    while sim.time() < seconds {
        k += 1;
        let a = k as f64 * 0.7;
        sim.command_twist(Twist4::new(
            0.08 * a.cos(),
            0.08 * a.sin(),
            0.02 * (0.3 * a).sin(),
            0.2,
        ));
        sim.step_for(0.2);
    }
    let wall = start.elapsed().as_secs_f64();
    eprintln!(
        "{seconds} s simulated in {wall:.3} s: {:.0}x real time, {:.2} us/substep",
        seconds / wall,
        wall / sim.steps() as f64 * 1e6
    );
}
