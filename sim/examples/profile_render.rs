//! Renders the wrist camera of the default 3-clip task over and over, for profilers:
//! `cargo run -p tether-sim --release --example profile_render -- FRAMES`.

use rand::SeedableRng;
use tether_sim::{CameraId, Image, Scene, Sim};

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5000);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let scene = Scene::sample_layout(3, &mut rng).with_grasp_at(0.4);
    let mut sim = Sim::new(scene, 7).expect("scene");
    sim.step_for(0.5);
    let mut img = Image::new(128, 128);
    let start = std::time::Instant::now();
    for _ in 0..frames {
        sim.render_into(CameraId::Wrist45, &mut img);
    }
    let per = start.elapsed().as_secs_f64() * 1e3 / frames as f64;
    println!("{frames} frames of wrist45 at 128x128: {per:.3} ms/frame");
}
