//! Writes the four camera views of a sampled 3-clip scene before and after a scripted
//! grasp-and-lift: `cargo run -p tether-sim --release --example snapshot -- --seed 3 --out DIR`.

use std::path::PathBuf;

use clap::Parser;
use rand::SeedableRng;
use tether_sim::{CameraId, Pose4, Scene, Sim, Vec3};

#[derive(Parser)]
struct Args {
    /// Seed of the layout and of the simulation.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Output directory; `before/` and `after/` are created inside.
    #[arg(long, default_value = "out/snapshot")]
    out: PathBuf,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 128)]
    resolution: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let mut scene = Scene::sample_layout(3, &mut rng);
    scene.cameras =
        tether_sim::CameraRig::default_with_resolution(args.resolution, args.resolution);
    let mut sim = Sim::new(scene, args.seed)?;
    sim.step_for(1.0);
    write_views(&mut sim, &args.out.join("before"))?;

    // Scripted grasp-and-lift at the first clip's marker, located from the truth.
    let s = sim.scene().cord.markers[0].s;
    let target = sim.cable().point_at(s);
    let yaw = {
        let t = sim.cable().tangent_at(s);
        t.y.atan2(t.x)
    };
    sim.open_gripper();
    sim.move_to(Pose4 {
        position: target + Vec3::new(0.0, 0.0, 0.08),
        yaw,
    });
    sim.settle_motion(5.0);
    sim.move_to(Pose4 {
        position: Vec3::new(target.x, target.y, 0.001),
        yaw,
    });
    sim.settle_motion(5.0);
    sim.close_gripper();
    sim.settle_motion(2.0);
    sim.move_to(Pose4 {
        position: target + Vec3::new(0.0, 0.05, 0.12),
        yaw,
    });
    sim.settle_motion(5.0);
    sim.step_for(0.5);
    write_views(&mut sim, &args.out.join("after"))?;
    eprintln!(
        "wrote {} (grasped: {}, t = {:.2} s)",
        args.out.display(),
        sim.holding(),
        sim.time()
    );
    Ok(())
}

fn write_views(sim: &mut Sim, dir: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    for (id, img) in CameraId::ALL.into_iter().zip(sim.render_all()) {
        img.save_png(&dir.join(format!("{}.png", id.name())))?;
    }
    Ok(())
}
