//! A laid cord comes to rest: static friction holds it (issue #6). Positions, not velocities,
//! are measured: with friction at velocity level the reported velocity was exactly zero while
//! the cord crept 20-30 mm in a minute.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tether_sim::{Scene, Sim};

#[test]
fn a_laid_cord_moves_less_than_half_a_millimetre_between_2_s_and_60_s() {
    for seed in 0..4 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = Scene::sample_layout(3, &mut rng);
        let mut sim = Sim::new(scene, seed).expect("sampled layouts are valid");
        sim.step_for(2.0);
        let before = sim.cable().x.clone();
        sim.step_for(58.0);
        let largest = before
            .iter()
            .zip(&sim.cable().x)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(
            largest < 5e-4,
            "layout {seed}: a particle moved {:.3} mm between 2 s and 60 s",
            largest * 1e3
        );
    }
}
