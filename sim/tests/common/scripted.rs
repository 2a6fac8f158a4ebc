//! The blind scripted insertion of `scripted_insertion.rs`, shared with the convergence test
//! and `examples/convergence.rs` (each includes this file as a module).

#![allow(dead_code)] // each includer uses part of it

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tether_sim::{CordShape, Pose4, Scene, Sim, Vec3};

/// Waypoints relative to the true clip pose, then a Gaussian wiggle around the press point.
/// It never looks at the cord.
pub fn scripted_insertion(sim: &mut Sim, rng: &mut impl Rng) -> bool {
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
pub fn trial(shape: CordShape, seed: u64) -> (f64, bool) {
    trial_at(shape, seed, None)
}

/// The same trial with the solver's substep set to `substep` (s) when given.
pub fn trial_at(shape: CordShape, seed: u64, substep: Option<f64>) -> (f64, bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scene = Scene::sample_single_clip(shape, &mut rng);
    if let Some(h) = substep {
        scene.solver.substep = h;
    }
    let yaw = scene.clips[0].yaw.to_degrees();
    let mut sim = Sim::new(scene, seed).expect("scene");
    sim.step_for(0.3);
    (yaw, scripted_insertion(&mut sim, &mut rng))
}

/// Two-sided p-value of McNemar's exact test: `b` and `c` discordant pairs (successes at only
/// one of the two steps) are Binomial(b + c, 1/2) under equal rates.
pub fn mcnemar_p(b: u32, c: u32) -> f64 {
    let n = b + c;
    let k = b.min(c);
    // Sum of C(n, i) / 2^n for i <= k, computed in floating point (n is at most a few hundred).
    let mut term = 0.5f64.powi(n as i32);
    let mut tail = term;
    for i in 0..k {
        term *= (n - i) as f64 / (i + 1) as f64;
        tail += term;
    }
    (2.0 * tail).min(1.0)
}
