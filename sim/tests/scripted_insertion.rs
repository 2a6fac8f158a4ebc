//! A scripted insertion that knows the true clip pose succeeds more often on the easy cord
//! shape than on the hard one, and on neither always nor never (issue #2).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tether_sim::{CordShape, Pose4, Scene, Sim, Vec3};

/// Waypoints relative to the true clip pose, then a Gaussian wiggle around the press point.
/// It never looks at the cord.
fn scripted_insertion(sim: &mut Sim, rng: &mut impl Rng) -> bool {
    let clip = sim.truth().clips[0];
    let at = |x: f64, y: f64, z: f64| Pose4 {
        position: clip.to_world(&Vec3::new(x, y, z)),
        yaw: clip.yaw,
    };
    let start = sim.scene().sample_route_start(0, rng);
    sim.move_to(start);
    sim.settle_motion(4.0);
    // Above the slot, then down beyond it: the cord is pulled taut across the slot.
    for wp in [at(0.07, 0.0, 0.04), at(0.09, 0.0, 0.004)] {
        sim.move_to(wp);
        sim.settle_motion(3.0);
    }
    let noise = Normal::new(0.0, 0.004).expect("sigma");
    for _ in 0..6 {
        let (dx, dy, dz) = (
            noise.sample(rng),
            noise.sample(rng),
            0.5 * noise.sample(rng),
        );
        sim.move_to(at(0.09 + dx, dy, (0.004 + dz).max(0.001)));
        sim.settle_motion(1.0);
    }
    sim.move_to(at(0.09, 0.0, 0.004));
    sim.settle_motion(1.0);
    sim.step_for(0.5);
    sim.truth().routed[0]
}

fn success_count(shape: CordShape, trials: u64) -> u64 {
    (0..trials)
        .filter(|&i| {
            let seed = 1000 + i;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let scene = Scene::sample_single_clip(shape, &mut rng);
            let mut sim = Sim::new(scene, seed).expect("scene");
            sim.step_for(0.3);
            scripted_insertion(&mut sim, &mut rng)
        })
        .count() as u64
}

#[test]
fn scripted_insertion_is_easier_on_the_easy_shape() {
    let easy = success_count(CordShape::Easy, 50);
    let hard = success_count(CordShape::Hard, 50);
    eprintln!("scripted insertion: easy {easy}/50, hard {hard}/50");
    assert!(
        easy > 0 && easy < 50,
        "easy shape: {easy}/50 must be neither 0 nor 100 %"
    );
    assert!(
        hard > 0 && hard < 50,
        "hard shape: {hard}/50 must be neither 0 nor 100 %"
    );
    // The paper's scripted baseline: 7/25 easy, 3/25 hard.
    assert!(
        easy >= 2 * hard && easy >= hard + 4,
        "easy {easy}/50 must clearly beat hard {hard}/50"
    );
}
