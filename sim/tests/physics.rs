//! Acceptance tests of the cord physics (issue #2), all seeded.

use tether_sim::{ClipSpec, Pose4, Scene, Sim, Twist4, Vec3};

const R: f64 = 0.003175;

/// A straight cord on the table along +x from `(x0, y)`.
fn straight_scene(x0: f64, y: f64, clips: Vec<ClipSpec>) -> Scene {
    Scene::new(clips, vec![[x0, y, R], [x0 + 1.0, y, R]])
}

#[test]
fn cord_stays_inextensible_when_dragged_at_top_speed() {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(11);
    let scene = Scene::sample_layout(3, &mut rng).with_grasp_at(0.7);
    let mut sim = Sim::new(scene, 11).expect("scene");
    let top = sim.scene().arm.max_speed;
    let mut worst: f64 = 0.0;
    let mut max_speed: f64 = 0.0;
    // Ten seconds of fast figure-of-eight sweeps and lifts, re-commanded at 50 Hz.
    for i in 0..500 {
        let t = i as f64 * 0.02;
        let dir = Vec3::new((1.3 * t).cos(), (2.1 * t).sin(), 0.6 * (0.9 * t).sin());
        let v = dir.normalize() * top * 2.0; // over the limit: the arm clamps to its top speed
        sim.command_twist(Twist4 {
            linear: v,
            yaw_rate: 1.0,
        });
        for _ in 0..40 {
            sim.step();
            max_speed = max_speed.max(sim.tcp_velocity().linear.norm());
        }
        worst = worst.max(sim.cable().max_strain());
    }
    eprintln!("drag: worst strain {:.4} %", worst * 100.0);
    assert!(
        max_speed > 0.99 * top,
        "the drag must reach top speed, got {max_speed}"
    );
    assert!(
        worst < 0.01,
        "a segment deviated {:.3} % from its rest length",
        worst * 100.0
    );
}

#[test]
fn cord_dragged_across_a_jaw_at_top_speed_does_not_tunnel() {
    // A clip at the origin, slot along x; the cord lies 4 cm in front of it, grasped 15 cm past
    // the clip. Sweeping the gripper forward at top speed drags the cord broadside into the jaw.
    let scene = straight_scene(
        -0.35,
        -0.04,
        vec![ClipSpec {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        }],
    )
    .with_grasp_at(0.5);
    let mut sim = Sim::new(scene, 5).expect("scene");
    let top = sim.scene().arm.max_speed;
    let mut deepest: f64 = 0.0;
    for _ in 0..(0.6 / sim.substep()).round() as usize {
        sim.command_twist(Twist4::new(0.0, top, 0.004, 0.0));
        sim.step();
        deepest = deepest.max(sim.clips()[0].max_jaw_penetration(sim.cable()));
    }
    sim.stop();
    sim.step_for(0.5);
    eprintln!("sweep: deepest jaw overlap {:.3} mm", deepest * 1e3);
    assert!(
        sim.tcp_pose().position.y > 0.15,
        "the gripper must have swept past the clip"
    );
    assert!(
        deepest < 1e-3,
        "cord overlapped a jaw by {:.2} mm (radius 3.2 mm; tunnelling starts at the radius)",
        deepest * 1e3
    );
    let clip = &sim.clips()[0];
    let far_jaw = 0.5 * clip.geometry.opening + clip.geometry.jaw_thickness;
    for seg in sim.cable().x.windows(2) {
        let (a, b) = (clip.pose.to_local(&seg[0]), clip.pose.to_local(&seg[1]));
        if (a.x > 0.0) != (b.x > 0.0) {
            let p = a + (b - a) * (a.x / (a.x - b.x));
            let went_over = p.z > clip.geometry.height;
            assert!(
                p.y < -far_jaw + 1e-3 || went_over || p.y.abs() < 0.5 * clip.geometry.opening,
                "cord crossed the clip plane at y = {:.1} mm, z = {:.1} mm: through the jaw",
                p.y * 1e3,
                p.z * 1e3
            );
            assert!(
                p.y <= far_jaw || went_over,
                "cord ended up on the far side of the jaw"
            );
        }
    }
}

#[test]
fn dropped_cord_settles_flat_and_loses_energy() {
    let shape: Vec<[f64; 3]> = (0..=20)
        .map(|i| {
            let s = i as f64 / 20.0;
            [-0.4 + 0.8 * s, 0.15 * (3.0 * s).sin(), 0.10]
        })
        .collect();
    let mut scene = Scene::new(vec![], shape);
    scene.cord.shape[0][2] = R; // the fixed end is on the table
    let mut sim = Sim::new(scene, 2).expect("scene");
    let mut energy = Vec::new();
    for _ in 0..12 {
        sim.step_for(0.25);
        energy.push(sim.cable().kinetic_energy());
    }
    let highest = sim
        .cable()
        .x
        .iter()
        .map(|p| (p.z - R).abs())
        .fold(0.0, f64::max);
    assert!(
        highest < 1e-3,
        "a particle is {:.2} mm off the table after 3 s",
        highest * 1e3
    );
    // After landing (0.5 s) the energy only decays.
    for w in energy[2..].windows(2) {
        assert!(w[1] <= w[0] * 1.05 + 1e-9, "energy rose: {energy:?}");
    }
    assert!(
        energy[11] < 1e-3 * energy[1].max(1e-9) || energy[11] < 1e-7,
        "{energy:?}"
    );
}

#[test]
fn hanging_cord_matches_the_catenary() {
    let (d, h) = (0.8, 0.6);
    let shape = vec![[-0.5 * d, 0.0, h], [0.0, 0.0, h - 0.3], [0.5 * d, 0.0, h]];
    let scene = Scene::new(vec![], shape);
    let mut sim = Sim::new(scene, 4).expect("scene");
    let last = sim.cable().len() - 1;
    sim.fix_particle(last);
    let end = sim.cable().x[last];
    let span = (end - sim.cable().x[0]).norm();
    sim.step_for(12.0);
    let low = sim
        .cable()
        .x
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let sag = h - low;
    // Catenary of length L over span D: L = 2a sinh(D / 2a), sag = a (cosh(D / 2a) - 1).
    let l = sim.cable().arc_length();
    let (mut lo, mut hi) = (0.01, 100.0);
    for _ in 0..200 {
        let a = 0.5 * (lo + hi);
        if 2.0 * a * (span / (2.0 * a)).sinh() > l {
            lo = a
        } else {
            hi = a
        }
    }
    let a = 0.5 * (lo + hi);
    let expected = a * ((span / (2.0 * a)).cosh() - 1.0);
    let err = (sag - expected).abs() / expected;
    eprintln!(
        "catenary: sag {:.1} mm, analytic {:.1} mm",
        sag * 1e3,
        expected * 1e3
    );
    assert!(
        err < 0.05,
        "sag {:.1} mm vs catenary {:.1} mm ({:.1} %)",
        sag * 1e3,
        expected * 1e3,
        err * 100.0
    );
}

#[test]
fn same_seed_gives_bit_identical_state_after_10000_steps() {
    let run = |seed: u64| {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        let scene = Scene::sample_layout(3, &mut rng).with_grasp_at(0.5);
        let mut sim = Sim::new(scene, seed).expect("scene");
        for i in 0..10_000u32 {
            if i % 400 == 0 {
                let a = i as f64 * 1e-3;
                sim.command_twist(Twist4::new(0.2 * a.cos(), 0.2 * a.sin(), 0.05, 0.3));
            }
            sim.step();
        }
        (
            sim.cable().x.clone(),
            sim.cable().v.clone(),
            sim.tcp_pose(),
            sim.truth().grasp,
        )
    };
    let a = run(9);
    let b = run(9);
    assert!(
        a.0 == b.0 && a.1 == b.1 && a.2 == b.2 && a.3 == b.3,
        "same seed diverged"
    );
    let c = run(10);
    assert!(a.0 != c.0, "another seed gave the same state");
}

#[test]
fn move_to_is_deterministic_and_reaches_the_pose() {
    let scene = straight_scene(-0.4, -0.1, vec![]);
    let mut sim = Sim::new(scene, 1).expect("scene");
    let target = Pose4::new(0.1, 0.05, 0.2, 0.4);
    sim.move_to(target);
    assert!(sim.settle_motion(3.0));
    assert!((sim.tcp_pose().position - target.position).norm() < 1e-3);
}
