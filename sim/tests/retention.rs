//! Clip retention (issue #6): a clipped cord leaves its clip only when pulled harder than the
//! clip's pull-out force, and it is the shoulder under the lips that holds it.

use tether_sim::{ClipSpec, Pose4, Scene, Sim, Vec3};

const R: f64 = 0.003175;

/// A cord pressed into a clip at the origin (slot along x), then let go, the arm lifted away.
fn clipped(seed: u64, edit: impl FnOnce(&mut Scene)) -> Sim {
    let shape = vec![
        [-0.25, 0.0, R],
        [-0.10, -0.04, R],
        [0.05, -0.04, R],
        [0.75, -0.04, R],
    ];
    let hold = Vec3::new(0.085, 0.0, 0.035);
    let grasp = (hold - Vec3::new(-0.25, 0.0, R)).norm() + 0.002;
    let mut scene = Scene::new(
        vec![ClipSpec {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        }],
        shape,
    );
    // The straight run past the bend must reach the grasp point.
    let bend = (Vec3::new(-0.10, -0.04, R) - Vec3::new(-0.25, 0.0, R)).norm();
    scene.cord.shape[2][0] = -0.10 + (grasp - bend);
    scene = scene.with_grasp_at(grasp);
    edit(&mut scene);
    let mut sim = Sim::new(scene, seed).expect("scene");
    sim.move_to(Pose4::new(hold.x, hold.y, hold.z, 0.0));
    sim.settle_motion(3.0);
    sim.move_to(Pose4::new(0.09, 0.0, 0.004, 0.0));
    sim.settle_motion(3.0);
    sim.step_for(0.3);
    sim.open_gripper();
    sim.step_for(0.3);
    sim.move_to(Pose4::new(0.09, 0.0, 0.25, 0.0));
    sim.settle_motion(3.0);
    sim.step_for(0.5);
    sim
}

/// Ramps a pull on the cord where it lies in the slot along `direction` from 0 at 2 N/s;
/// returns the force (N) at which the cord left the slot, or `None` if it stayed up to `max`.
fn pull_out_force(sim: &mut Sim, direction: Vec3, max: f64) -> Option<f64> {
    let clip = sim.truth().clips[0].position;
    let (s, _, d) = sim.cable().closest_point(&Vec3::new(clip.x, clip.y, R));
    assert!(
        d < 0.004,
        "the cord lies in the slot ({d} m from its centre)"
    );
    let dir = direction.normalize();
    let rate = 2.0;
    let dt = 0.01;
    let mut f = 0.0;
    while f <= max {
        sim.set_pull(Some((s, dir * f)));
        sim.step_for(dt);
        if !sim.truth().routed[0] {
            return Some(f);
        }
        f += rate * dt;
    }
    None
}

#[test]
fn a_clipped_cord_leaves_only_above_the_clips_pull_out_force() {
    let mut sim = clipped(1, |_| {});
    assert!(
        sim.truth().routed[0],
        "pressed in and let go, the cord is routed"
    );
    assert!(sim.latched()[0], "and the lips have closed over it");
    let nominal = sim.scene().clip_geometry.pull_out_force;
    let up = pull_out_force(&mut sim, Vec3::z(), 3.0 * nominal).expect("it leaves in the end");
    // Above the nominal force (the cord's weight and stiffness add a little), and not by much.
    assert!(
        (nominal..=1.4 * nominal).contains(&up),
        "straight up, the cord left at {up:.2} N (pull-out force {nominal} N)"
    );
    // A property of the clip, not of the time step.
    let mut fine = clipped(1, |scene| scene.solver.substep *= 0.5);
    let up_fine = pull_out_force(&mut fine, Vec3::z(), 3.0 * nominal).expect("it leaves");
    assert!(
        (up - up_fine).abs() < 0.1 * nominal,
        "pull-out force {up:.2} N at the default substep, {up_fine:.2} N at half of it"
    );
}

#[test]
fn a_pull_up_and_along_the_slot_needs_at_least_the_same_lift() {
    let mut sim = clipped(2, |_| {});
    let nominal = sim.scene().clip_geometry.pull_out_force;
    // 45 degrees up and along the slot: the cord slides along it, but it leaves only when the
    // upward part of the pull beats the shoulder.
    let f = pull_out_force(&mut sim, Vec3::new(1.0, 0.0, 1.0), 4.0 * nominal)
        .expect("it leaves in the end");
    let lift = f / 2f64.sqrt();
    assert!(
        lift >= nominal && lift <= 1.6 * nominal,
        "up and along, the cord left at {f:.2} N, {lift:.2} N of it upward (pull-out force {nominal} N)"
    );
}

#[test]
fn without_the_shoulder_a_clipped_cord_leaves_at_a_small_fraction_of_the_force() {
    let nominal = tether_sim::ClipGeometry::default().pull_out_force;
    let mut sim = clipped(1, |scene| scene.clip_geometry.pull_out_force = 0.0);
    assert!(sim.truth().routed[0], "pressed in");
    let up = pull_out_force(&mut sim, Vec3::z(), 3.0 * nominal).expect("it leaves");
    assert!(
        up < 0.5 * nominal,
        "with no shoulder the lips alone held the cord to {up:.2} N"
    );
}
