//! The truth-seeing route demonstrator on a later clip of a layout, staged as `tether collect
//! route` stages it (the clips before inserted, `pickup` at the clip's marker, the carry to the
//! route start) with the real `pickup` and `go_next` plugins of this build.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tether_cable::expert::Roles;
use tether_runtime::registry::Registry;

/// The repository root (the layouts and the models they name live there).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("cable/ has a parent")
        .to_path_buf()
}

/// The workspace's plugins, built next to the test binary's directory (`make test` builds
/// them first).
fn plugins() -> Registry {
    let dir = std::env::current_exe()
        .ok()
        .and_then(|p| Some(p.parent()?.parent()?.to_path_buf()))
        .expect("the test binary's directory");
    let mut registry = Registry::default();
    registry.load_dir(&dir);
    assert!(
        registry.primitives.contains_key("pickup") && registry.primitives.contains_key("go_next"),
        "no pickup/go_next plugins in {}: build the workspace first (`cargo build --workspace`, as `make test` does)",
        dir.display()
    );
    registry
}

/// three_clips_a's third clip: clip 1 sits 9 cm to the side of its slot axis, so the cord
/// pulled from clip 1 to the grasp crosses the slot line at 35 degrees. Pressed and drawn where
/// it crosses (the demonstrator before the hook), it was clipped in in 4 of these 15 staged
/// scenes and ended on the table beside the slot in most of the rest; hooked around the near
/// jaw, in 10 of 15 (docs/experiments.md, "The hook"). Each routed demonstration ends drawn
/// past the clip, where the learned route is taught to stop.
#[test]
fn the_demonstrator_routes_a_cord_that_meets_the_slot_steeply() {
    let registry = plugins();
    let layout = root().join("configs/tasks/three_clips_a.toml");
    let task = tether_cable::cell::load(&layout).expect("three_clips_a.toml");
    let (mut staged, mut routed) = (0, 0);
    let mut stopped_short = Vec::new();
    for seed in 0..16u64 {
        // As `examples/entry_probe` draws them: the layout seed first (unused with a fixed
        // layout), then the staging and the insertion.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let _layout_seed: u64 = rng.gen();
        let scene = tether_cable::cell::scene(&task, seed).expect("scene");
        let Ok(mut ctx) = tether_cable::stage::stage(
            &registry,
            &task,
            scene,
            seed,
            2,
            &Roles::default(),
            &mut rng,
        ) else {
            continue;
        };
        staged += 1;
        if tether_cable::demonstrator::insert(&mut ctx, 2, &mut rng) {
            routed += 1;
            // Where it holds still, saying "done": drawn at least as far past the clip as the
            // `route` primitive's success check looks (skills/route `success_past`, 5 cm).
            let sim = tether_cable::sim_backend::sim_of(&ctx).expect("simulator");
            let end = sim.truth().clips[2].to_local(&sim.tcp_pose().position);
            if end.x < 0.05 {
                stopped_short.push((seed, end.x));
            }
        }
    }
    assert!(
        stopped_short.is_empty(),
        "routed demonstrations that hold still short of 5 cm past the clip (seed, m): {stopped_short:?}"
    );
    assert!(staged >= 12, "only {staged} of 16 scenes staged");
    assert!(
        routed * 2 >= staged,
        "the demonstrator routed {routed} of {staged} staged scenes (pressed where the cord crosses, it routed 4 of 15)"
    );
}
