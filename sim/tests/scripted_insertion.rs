//! A scripted insertion that knows the true clip pose succeeds more often on the easy cord
//! shape than on the hard one, and on neither always nor never (issue #2).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tether_sim::{CordShape, Pose4, Scene, Sim, Vec3};

/// Waypoints relative to the true clip pose, then a Gaussian wiggle around the press point.
/// It never looks at the cord.
fn scripted_insertion(sim: &mut Sim, rng: &mut impl Rng) -> bool {
    // Press point 6 cm beyond the clip along its slot: tight enough to pull the cord into the
    // slot, loose enough that the cord's shape near the grasp still matters.
    let px = 0.06;
    let clip = sim.truth().clips[0];
    let at = |x: f64, y: f64, z: f64| Pose4 {
        position: clip.to_world(&Vec3::new(x, y, z)),
        yaw: clip.yaw,
    };
    // The route start box of the runtime's primitives (dev-dependency only: `sim` itself knows
    // nothing of plugins).
    let b = tether_skill_api::StartBox::default();
    let h = b.half_size();
    let offset = [
        rng.gen_range(-h[0]..h[0]),
        rng.gen_range(-h[1]..h[1]),
        rng.gen_range(-h[2]..h[2]),
    ];
    let c = &sim.scene().clips[0];
    let p = b.point(c.x, c.y, c.yaw, offset);
    let start = Pose4 {
        position: Vec3::new(p[0], p[1], p[2]),
        yaw: c.yaw,
    };
    sim.move_to(start);
    sim.settle_motion(4.0);
    // Above the slot, then down beyond it: the cord is pulled taut across the slot.
    for wp in [at(0.05, 0.0, 0.04), at(px, 0.0, 0.004)] {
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
        sim.move_to(at(px + dx, dy, (0.004 + dz).max(0.001)));
        sim.settle_motion(1.0);
    }
    sim.move_to(at(px, 0.0, 0.004));
    sim.settle_motion(1.0);
    sim.step_for(0.5);
    sim.truth().routed[0]
}

/// One seeded single-clip trial: the clip's yaw (degrees) and whether the insertion routed.
fn trial(shape: CordShape, seed: u64) -> (f64, bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let scene = Scene::sample_single_clip(shape, &mut rng);
    let yaw = scene.clips[0].yaw.to_degrees();
    let mut sim = Sim::new(scene, seed).expect("scene");
    sim.step_for(0.3);
    (yaw, scripted_insertion(&mut sim, &mut rng))
}

fn success_count(shape: CordShape, trials: u64) -> u64 {
    (0..trials).filter(|&i| trial(shape, 1000 + i).1).count() as u64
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
        easy >= 2 * hard && easy >= hard + 10,
        "easy {easy}/50 must clearly beat hard {hard}/50"
    );
}

/// Not a check: success by clip yaw over 200 fresh seeds per shape, for tuning.
/// `cargo test -p tether-sim --test scripted_insertion -- --ignored --nocapture`
#[test]
#[ignore]
fn report_rates_by_yaw() {
    let n = 200;
    for shape in [CordShape::Easy, CordShape::Hard] {
        let mut by_yaw = [[0u32; 2]; 5];
        for i in 0..n {
            let (yaw, ok) = trial(shape, 20_000 + i);
            let bin = ((yaw / 9.0) as usize).min(4);
            by_yaw[bin][0] += ok as u32;
            by_yaw[bin][1] += 1;
        }
        let total: u32 = by_yaw.iter().map(|b| b[0]).sum();
        eprintln!("{shape:?}: {total}/{n}; [successes, trials] per 9-degree yaw bin: {by_yaw:?}");
    }
}
