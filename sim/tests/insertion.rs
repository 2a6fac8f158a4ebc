//! Acceptance tests of clip insertion physics (issue #2), all seeded.

use tether_sim::{ClipSpec, Pose4, Scene, Sim, Vec3};

const R: f64 = 0.003175;

/// A clip at the origin with its slot at `yaw`. The cord leaves its fixed end 25 cm before the
/// clip, runs 4 cm in front of it, and is grasped 8.5 cm past it with `slack` metres more cord
/// than the straight line needs; the gripper then lifts it to span taut above the slot.
fn taut_over_clip(yaw: f64, slack: f64, seed: u64) -> Sim {
    taut_over_clip_with(yaw, slack, seed, |_| {})
}

/// A clip at the origin with slot yaw `yaw`; the cord leaves its fixed end 25 cm before the
/// clip, runs 4 cm in front of it and is grasped where `grasp` metres of cord have passed, so
/// that holding it at `hold` leaves it taut but for `grasp - |hold - end|`.
fn cord_past_clip(yaw: f64, hold: Vec3, slack: f64) -> Scene {
    let a = Vec3::new(-0.25, 0.0, R);
    let b = Vec3::new(-0.10, -0.04, R);
    let grasp = (hold - a).norm() + slack;
    let c = Vec3::new(b.x + (grasp - (b - a).norm()), -0.04, R);
    let shape = vec![
        [a.x, a.y, a.z],
        [b.x, b.y, b.z],
        [c.x, c.y, c.z],
        [0.75, -0.04, R],
    ];
    Scene::new(
        vec![ClipSpec {
            x: 0.0,
            y: 0.0,
            yaw,
        }],
        shape,
    )
    .with_grasp_at(grasp)
}

fn taut_over_clip_with(yaw: f64, slack: f64, seed: u64, edit: impl FnOnce(&mut Scene)) -> Sim {
    let hold = Vec3::new(0.085, 0.0, 0.035);
    let mut scene = cord_past_clip(yaw, hold, slack);
    edit(&mut scene);
    let mut sim = Sim::new(scene, seed).expect("scene");
    sim.move_to(Pose4 {
        position: hold,
        yaw: 0.0,
    });
    sim.settle_motion(3.0);
    sim.step_for(0.3);
    sim
}

/// Lowers the held cord onto the clip and presses it down.
fn press(sim: &mut Sim) {
    sim.move_to(Pose4::new(0.09, 0.0, 0.004, 0.0));
    sim.settle_motion(3.0);
    sim.step_for(0.3);
}

#[test]
fn pressing_a_taut_cord_into_an_aligned_slot_routes_it() {
    let mut sim = taut_over_clip(0.0, 0.002, 1);
    assert!(!sim.truth().routed[0], "not routed before pressing");
    press(&mut sim);
    assert!(
        sim.truth().routed[0],
        "pressing into an aligned slot must route the cord"
    );
}

#[test]
fn pressing_at_60_degrees_off_the_slot_does_not_route() {
    let mut sim = taut_over_clip(60f64.to_radians(), 0.002, 1);
    press(&mut sim);
    assert!(
        !sim.truth().routed[0],
        "a cord 60 degrees off the slot cannot enter it"
    );
    assert!(sim.truth().behind[0], "it rests on the clip instead");
}

#[test]
fn routed_cord_survives_a_pull_along_the_slot_and_a_lift_by_the_gripper() {
    let mut sim = taut_over_clip(0.0, 0.002, 2);
    press(&mut sim);
    assert!(sim.truth().routed[0]);
    let before = sim.truth().grasp.expect("held").s;
    // Moderate pull along the slot: 3 cm further along +x, low.
    sim.move_to(Pose4::new(0.12, 0.0, 0.006, 0.0));
    sim.settle_motion(3.0);
    sim.step_for(0.3);
    assert!(
        sim.truth().routed[0],
        "a moderate pull along the slot must not unroute"
    );
    // Lift 15 cm at top speed: the grasp cannot pull harder than its slip force along the
    // cord, which is below the clip's pull-out force (tests/retention.rs pulls harder).
    sim.move_to(Pose4::new(0.12, 0.0, 0.16, 0.0));
    sim.settle_motion(3.0);
    sim.step_for(0.3);
    let slid = sim.truth().grasp.is_none_or(|g| g.s > before + 0.01);
    assert!(slid, "the lift pulled the cord through the fingers");
    assert!(
        sim.truth().routed[0],
        "the cord slides through the fingers before it leaves the clip"
    );
}

#[test]
fn the_lip_is_what_holds_the_cord_against_a_small_lift() {
    let lifted = |lip: bool| {
        let mut sim = taut_over_clip_with(0.0, 0.002, 3, |scene| {
            if !lip {
                scene.clip_geometry.lip_gap = scene.clip_geometry.opening;
            }
        });
        press(&mut sim);
        assert!(sim.truth().routed[0], "pressed in (lip: {lip})");
        sim.move_to(Pose4::new(0.09, 0.0, 0.014, 0.0));
        sim.settle_motion(3.0);
        sim.step_for(0.5);
        sim.truth().routed[0]
    };
    assert!(
        lifted(true),
        "with its lip the clip holds the cord under a 1 cm lift"
    );
    assert!(
        !lifted(false),
        "without the lip the same lift pulls the cord out"
    );
}
/// The blind scripted press fails once the clip is yawed more than about 10 degrees from the
/// incoming cord; a skilled insertion (hold the cord close to the clip with slack, lower it
/// onto the slot, then draw it along) routes at every yaw of the paper's 0-45 degree range.
/// This is what leaves room for a learned policy to beat the scripted one.
#[test]
fn a_skilled_insertion_routes_at_every_yaw_up_to_45_degrees() {
    for slack in [0.02, 0.03] {
        for phi in [0.0f64, 15.0, 30.0, 45.0] {
            let yaw = phi.to_radians();
            let clip = Pose4::new(0.0, 0.0, 0.0, yaw);
            let hold = clip.to_world(&Vec3::new(0.03, 0.0, 0.03));
            let mut sim = Sim::new(cord_past_clip(yaw, hold, slack), 1).expect("scene");
            for wp in [
                hold,
                clip.to_world(&Vec3::new(0.03, 0.0, 0.003)),
                clip.to_world(&Vec3::new(0.07, 0.0, 0.003)),
            ] {
                sim.move_to(Pose4 { position: wp, yaw });
                sim.settle_motion(3.0);
            }
            sim.step_for(0.3);
            assert!(
                sim.truth().routed[0],
                "skilled insertion failed at {phi} degrees with {slack} m slack"
            );
        }
    }
}
