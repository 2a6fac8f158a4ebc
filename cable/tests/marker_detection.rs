//! The pickup marker detector under the visual randomisation (issue #6): on sampled layouts,
//! each with its own light, colours, sensor noise and camera mounts, the top camera still
//! finds every clip's marker, where it is on the table.

use tether_cable::cell;
use tether_cable::sim_backend::SimHardware;
use tether_marker_detect::{find_marker, to_table, GraspParams};
use tether_runtime::backend::Backend;
use tether_sim::Sim;

/// The detector's worst errors over every marker of `episodes` sampled 3-clip episodes, on
/// the table: how far the detected point lies from the cord (m; the fingers, 4 cm open, must
/// straddle it), and how far along the cord from the marker's centre (m; the marker is 6 cm
/// long). `None` when a marker is not found.
fn worst_errors(randomise: bool, episodes: u64) -> Option<(f64, f64)> {
    let min_area = GraspParams::default().min_area;
    let (mut across, mut along): (f64, f64) = (0.0, 0.0);
    for seed in 0..episodes {
        let mut text = cell::sample_task(3, seed, false).expect("sampled task");
        if !randomise {
            text.push_str("\n[appearance]\nrandomise = false\n");
        }
        let task = cell::parse(std::path::Path::new("sampled.toml"), &text).expect("task");
        let scene = cell::scene(&task, seed).expect("scene");
        let markers: Vec<_> = scene.cord.markers.clone();
        let mut hw = SimHardware::new(Sim::new(scene, seed).expect("sim"), Vec::new());
        let image = hw.capture("top").expect("top image");
        let calib = hw.calibration("top").expect("calibration");
        let cable = hw.sim().cable();
        for m in &markers {
            let det = match find_marker(&image, m.colour, min_area) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("episode {seed}: marker {:?} not found: {e}", m.colour);
                    return None;
                }
            };
            let (p, _) = to_table(&det, &calib, cable.radius).expect("on the table");
            let (s, _, d) = cable.closest_point(&tether_sim::Vec3::from(p));
            across = across.max(d);
            along = along.max((s - m.s).abs());
        }
    }
    Some((across, along))
}

/// Every marker of `episodes` episodes found under 6 mm off the cord and 3 cm along it.
fn assert_found_on_the_cord(randomise: bool, episodes: u64) {
    let (across, along) = worst_errors(randomise, episodes).expect("every marker found");
    assert!(
        across < 0.006 && along < 0.03,
        "randomised look: {randomise}; worst: {:.1} mm off the cord, {:.1} mm along it from the marker's centre",
        across * 1e3,
        along * 1e3
    );
}

#[test]
fn every_marker_is_found_on_the_cord_under_randomised_looks() {
    assert_found_on_the_cord(true, 24);
}

#[test]
fn and_with_the_nominal_look() {
    assert_found_on_the_cord(false, 6);
}
