//! Camera behaviour the rest of the system relies on (issue #2), seeded.

use rand::SeedableRng;
use tether_sim::{CameraId, ClipSpec, Image, Pose4, Scene, Sim, Vec3};

const R: f64 = 0.003175;

/// A settled scene with one clip at the origin and the cord straight along x at `y`.
fn cord_at(y: f64) -> Sim {
    let scene = Scene::new(
        vec![ClipSpec {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        }],
        vec![[-0.35, y, R], [0.65, y, R]],
    );
    let mut sim = Sim::new(scene, 3).expect("scene");
    sim.step_for(0.3);
    sim
}

/// Share of pixels within `half` pixels of where `sim`'s `camera` sees `p` whose colour
/// differs by more than 40 grey levels in some channel between the two images.
fn changed_near(sim: &Sim, camera: CameraId, p: Vec3, half: i64, a: &Image, b: &Image) -> f64 {
    let (u, v, _) = sim.camera_model(camera).project(&p).expect("point in view");
    let (mut changed, mut n) = (0, 0);
    for y in (v as i64 - half).max(0)..(v as i64 + half).min(a.height as i64) {
        for x in (u as i64 - half).max(0)..(u as i64 + half).min(a.width as i64) {
            let (pa, pb) = (
                a.pixel(x as usize, y as usize),
                b.pixel(x as usize, y as usize),
            );
            changed += pa.iter().zip(pb).any(|(p, q)| p.abs_diff(q) > 40) as usize;
            n += 1;
        }
    }
    changed as f64 / n as f64
}

/// Pixel distance, in `camera`'s image, between where the two cords cross the clip's
/// mid-plane (x = 0).
fn crossing_shift(a: &Sim, b: &Sim, camera: CameraId) -> f64 {
    let crossing = |sim: &Sim| {
        let x = &sim.cable().x;
        let k = x
            .windows(2)
            .position(|w| (w[0].x < 0.0) != (w[1].x < 0.0))
            .expect("cord crosses x = 0");
        let t = x[k].x / (x[k].x - x[k + 1].x);
        x[k] + (x[k + 1] - x[k]) * t
    };
    let cam = a.camera_model(camera);
    let (ua, va, _) = cam.project(&crossing(a)).expect("in view");
    let (ub, vb, _) = cam.project(&crossing(b)).expect("in view");
    ((ua - ub).powi(2) + (va - vb).powi(2)).sqrt()
}

/// The paper's main failure: a cord resting behind a clip instead of in it. In the side camera
/// the two states are about one pixel apart and the clip's surroundings barely change; a wrist
/// camera above the clip sees them several pixels apart.
#[test]
fn cord_behind_a_clip_looks_like_a_routed_one_from_the_side() {
    let mut routed = cord_at(0.0);
    let behind_y = 0.5 * 0.010 + 0.008 + R + 0.0005; // resting against the far jaw's back face
    let mut behind = cord_at(behind_y);
    assert!(
        routed.truth().routed[0],
        "the cord laid in the slot is routed"
    );
    assert!(
        behind.truth().behind[0] && !behind.truth().routed[0],
        "the cord at the back is behind"
    );
    let clip = Vec3::new(0.0, 0.0, 0.008);
    let side_px = crossing_shift(&routed, &behind, CameraId::Side);
    let (side_r, side_b) = (routed.render(CameraId::Side), behind.render(CameraId::Side));
    let side_changed = changed_near(&routed, CameraId::Side, clip, 8, &side_r, &side_b);
    for sim in [&mut routed, &mut behind] {
        sim.move_to(Pose4::new(0.06, 0.0, 0.08, 0.0));
        sim.settle_motion(3.0);
    }
    let wrist_px = crossing_shift(&routed, &behind, CameraId::Wrist45);
    eprintln!("routed vs behind: side {side_px:.2} px apart ({side_changed:.3} of the clip window changes), wrist45 {wrist_px:.2} px");
    assert!(
        side_px < 1.5,
        "side camera sees the states {side_px:.2} px apart"
    );
    assert!(
        side_changed < 0.15,
        "side camera: {side_changed:.3} of the pixels around the clip change"
    );
    assert!(
        wrist_px > 4.0 * side_px,
        "wrist camera sees them {wrist_px:.2} px apart, side {side_px:.2}"
    );
}

#[test]
fn images_show_the_scene_and_the_arm_occludes_the_top_view() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let scene = Scene::sample_layout(3, &mut rng);
    let mut sim = Sim::new(scene, 3).expect("scene");
    sim.step_for(0.2);
    let top = sim.render(CameraId::Top);
    let cam = sim.camera_model(CameraId::Top);
    // Every marker is visible in its own colour where the top camera projects it.
    for m in sim.scene().cord.markers.clone() {
        let p = sim.cable().point_at(m.s);
        let (u, v, _) = cam.project(&p).expect("marker in view");
        let px = top.pixel(u as usize, v as usize);
        let dominant = (0..3).max_by_key(|&c| m.colour[c]).expect("rgb");
        assert!(
            (0..3).all(|c| c == dominant || px[dominant] > px[c] + 30),
            "marker {:?} at ({u:.0},{v:.0}) looks {px:?}",
            m.colour
        );
    }
    // Moving the arm over the first marker hides it from the top camera.
    let p = sim.cable().point_at(sim.scene().cord.markers[0].s);
    let (u, v, _) = cam.project(&p).expect("visible");
    let before = top.pixel(u as usize, v as usize);
    sim.move_to(Pose4::new(p.x, p.y, 0.15, 0.0));
    sim.settle_motion(3.0);
    let after = sim.render(CameraId::Top).pixel(u as usize, v as usize);
    assert_ne!(before, after, "the arm must occlude what is under it");
}

#[test]
fn rendering_is_deterministic_and_resolution_configurable() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut scene = Scene::sample_layout(2, &mut rng);
    scene.cameras = tether_sim::CameraRig::default_with_resolution(64, 48);
    let mut a = Sim::new(scene.clone(), 4).expect("scene");
    let mut b = Sim::new(scene, 4).expect("scene");
    a.step_for(0.1);
    b.step_for(0.1);
    for id in CameraId::ALL {
        let (ia, ib) = (a.render(id), b.render(id));
        assert_eq!(ia, ib, "{} differs between identical runs", id.name());
    }
    let side = a.render(CameraId::Side);
    assert_eq!((side.width, side.height), (64, 48));
}

/// Along a straight, slanted cord lying on the table (under a pixel wide in the side camera),
/// the weakest column's coverage over the strongest's: unlit, a white cord on a black table,
/// per image column the brightest pixel is the share of it the cord covers. A cord drawn as
/// dashes has columns it does not touch.
fn side_view_steadiness(supersample: usize) -> f64 {
    let y = |x: f64| 0.12 + 0.08 * x;
    let view = || {
        let shape = vec![[-0.35, y(-0.35), R], [0.65, y(0.65), R]];
        let mut scene = Scene::new(Vec::new(), shape);
        scene.cameras.side.supersample = supersample;
        let look = &mut scene.appearance;
        look.shadows = false;
        (look.light, look.ambient) = ([0.0; 3], [1.0; 3]);
        (look.table, look.cord) = ([[0.0; 3]; 2], [1.0; 3]);
        let mut sim = Sim::new(scene, 3).expect("scene");
        let img = sim.render(CameraId::Side);
        let cam = sim.camera_model(CameraId::Side);
        let cols = [-0.2, 0.3].map(|x| cam.project(&Vec3::new(x, y(x), R)).expect("in view").0);
        (img, cols)
    };
    let (img, cols) = view();
    let contrast: Vec<u8> = (cols[0].ceil() as usize..cols[1].floor() as usize)
        .map(|x| {
            (0..img.height)
                .map(|y| img.pixel(x, y)[0])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let lo = contrast.iter().copied().min().unwrap_or(0) as f64;
    let hi = contrast.iter().copied().max().unwrap_or(1).max(1) as f64;
    lo / hi
}

#[test]
fn supersampling_draws_the_thin_cord_in_the_side_camera_as_a_steady_line() {
    let (ss2, ss1) = (side_view_steadiness(2), side_view_steadiness(1));
    assert!(
        ss2 >= 0.4,
        "with four samples per pixel the cord shows in every column ({ss2:.2}; a 0.8 px cord covers one or two of a column's two sample rows)"
    );
    assert!(
        ss1 < 0.2,
        "one sample per pixel breaks the sub-pixel cord into dashes, what this test guards ({ss1:.2})"
    );
}

#[test]
fn a_lifted_cord_casts_a_shadow_where_the_light_puts_it() {
    let top = |shadows: bool| {
        let mut scene = Scene::new(Vec::new(), vec![[-0.35, 0.0, R], [0.65, 0.0, R]]);
        scene.appearance.shadows = shadows;
        let scene = scene.with_grasp_at(0.45);
        let mut sim = Sim::new(scene, 3).expect("scene");
        let held = sim.cable().point_at(0.45);
        sim.move_to(Pose4::new(held.x, held.y, 0.12, 0.0));
        sim.settle_motion(3.0);
        sim.step_for(0.3);
        let img = sim.render(CameraId::Top);
        (sim, img)
    };
    let ((sim, lit), (_, plain)) = (top(true), top(false));
    // A point of the lifted cord 3 cm from the fingers and where the light throws it.
    let s = sim.truth().grasp.expect("held").s - 0.03;
    let p = sim.cable().point_at(s);
    assert!(p.z > 0.05, "the cord is lifted ({} m)", p.z);
    let d = Vec3::from(sim.scene().appearance.light_dir).normalize();
    let shadow = Vec3::new(p.x - d.x * p.z / d.z, p.y - d.y * p.z / d.z, 0.0);
    let cam = sim.camera_model(CameraId::Top);
    let (u, v, _) = cam.project(&shadow).expect("in view");
    let grey = |img: &Image| {
        let q = img.pixel(u as usize, v as usize);
        q.iter().map(|&c| c as f64).sum::<f64>()
    };
    assert!(
        grey(&lit) < 0.8 * grey(&plain),
        "the table where the shadow falls is darker with shadows ({} vs {})",
        grey(&lit),
        grey(&plain)
    );
}

#[test]
fn randomised_looks_are_seeded_and_the_noise_depends_on_time_not_on_render_count() {
    use rand::SeedableRng;
    let sim_with = |look_seed: u64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(look_seed);
        let mut scene = Scene::sample_layout(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        scene.appearance = tether_sim::Appearance::randomised(&mut rng);
        scene.cameras = scene.cameras.jittered(&mut rng);
        Sim::new(scene, 1).expect("scene")
    };
    let (mut a, mut b, mut c) = (sim_with(5), sim_with(5), sim_with(6));
    let first = a.render(CameraId::Side);
    assert_eq!(
        first,
        a.render(CameraId::Side),
        "rendering again changes nothing"
    );
    assert_eq!(
        first,
        b.render(CameraId::Side),
        "the same seed gives the same look"
    );
    assert_ne!(
        first,
        c.render(CameraId::Side),
        "another seed gives another look"
    );
    a.step();
    b.step();
    let _ = b.render(CameraId::Wrist45);
    let later = a.render(CameraId::Side);
    assert_ne!(
        first, later,
        "the sensor noise changes from one instant to the next"
    );
    assert_eq!(
        later,
        b.render(CameraId::Side),
        "whatever else was rendered in between"
    );
}

#[test]
fn fixed_mounts_draw_the_randomised_light_and_colours_and_leave_the_cameras_where_the_rig_puts_them(
) {
    use rand::SeedableRng;
    let nominal = Scene::sample_layout(2, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    let (mut full, mut fixed) = (nominal.clone(), nominal.clone());
    full.randomise_look(9);
    fixed.randomise_appearance(9);
    assert_eq!(
        fixed.appearance, full.appearance,
        "the same light and colours for the same seed"
    );
    assert_ne!(
        fixed.appearance, nominal.appearance,
        "a drawn look, not the nominal one"
    );
    assert_eq!(fixed.cameras, nominal.cameras, "no camera moved");
    assert_ne!(
        full.cameras, nominal.cameras,
        "while randomise_look moves them"
    );
}
