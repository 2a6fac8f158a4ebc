//! Prints a hash of the simulator's trajectories and frames over a few seeded scenes, so that a
//! change meant to be a pure speed-up can be checked to leave every seeded outcome bit-identical:
//! `cargo run -p tether-sim --release --example fingerprint` before and after, compare the lines.
//! (The hashes are of this build on this machine; they are not golden values for a test.)

use rand::SeedableRng;
use tether_sim::{Scene, Sim, Twist4};

/// FNV-1a, 64 bits: enough to tell two byte streams apart, no dependency.
struct Fnv(u64);

impl Fnv {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 = (self.0 ^ x as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn f64s(&mut self, v: impl IntoIterator<Item = f64>) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}

fn main() {
    let mut all = Fnv(0xcbf2_9ce4_8422_2325);
    for (clips, seed) in [(1usize, 3u64), (2, 11), (3, 7), (3, 29)] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let scene = Scene::sample_layout(clips, &mut rng).with_grasp_at(0.4);
        let mut sim = Sim::new(scene, seed).expect("scene");
        let (mut physics, mut frames) = (Fnv(all.0), Fnv(all.0));
        for k in 1..=40u64 {
            let a = k as f64 * 0.7;
            sim.command_twist(Twist4::new(
                0.08 * a.cos(),
                0.08 * a.sin(),
                0.03 * (0.3 * a).sin(),
                0.3 * (0.5 * a).cos(),
            ));
            if k == 30 {
                sim.open_gripper();
            }
            sim.step_for(0.2);
            let c = sim.cable();
            physics.f64s(c.x.iter().flat_map(|p| [p.x, p.y, p.z]));
            physics.f64s(c.v.iter().flat_map(|p| [p.x, p.y, p.z]));
            if k % 5 == 0 {
                for img in sim.render_all() {
                    frames.bytes(&img.data);
                }
            }
        }
        println!(
            "{clips} clips seed {seed:>2}: physics {:016x} frames {:016x}",
            physics.0, frames.0
        );
        all.f64s([f64::from_bits(physics.0), f64::from_bits(frames.0)]);
    }
    println!("all: {:016x}", all.0);
}
