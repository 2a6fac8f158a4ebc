//! Does a laid cord come to rest? Sampled 3-clip layouts, the cord laid flat as before every
//! episode: the largest particle displacement between `from` and `to` seconds after it is laid,
//! and how many particles moved more than 0.1 mm.
//!
//! `cargo run --release -p tether-sim --example rest -- [LAYOUTS] [FROM_S] [TO_S]`
//! (defaults: 8 layouts, 2 s, 60 s).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tether_sim::{Scene, Sim};

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let layouts = args.first().copied().unwrap_or(8.0) as u64;
    let from = args.get(1).copied().unwrap_or(2.0);
    let to = args.get(2).copied().unwrap_or(60.0);
    for seed in 0..layouts {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = Scene::sample_layout(3, &mut rng);
        let mut sim = match Sim::new(scene, seed) {
            Ok(s) => s,
            Err(e) => {
                println!("layout {seed}: {e}");
                continue;
            }
        };
        sim.step_for(from);
        let before = sim.cable().x.clone();
        sim.step_for(to - from);
        let after = &sim.cable().x;
        let d: Vec<f64> = before
            .iter()
            .zip(after)
            .map(|(a, b)| (a - b).norm())
            .collect();
        let max = d.iter().cloned().fold(0.0, f64::max);
        let moving = d.iter().filter(|&&x| x > 1e-4).count();
        println!(
            "layout {seed}: largest displacement {from} s -> {to} s: {:.3} mm, {moving} of {} particles moved > 0.1 mm",
            max * 1e3,
            d.len()
        );
    }
}
