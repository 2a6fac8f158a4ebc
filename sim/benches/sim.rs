//! Simulator speed: physics real-time factor and camera frame cost, and how both scale with
//! segment count and resolution. `cargo bench -p tether-sim`.
//!
//! Criterion measures each case; a summary table at the end prints the ratios the issue asks
//! for (real-time factor, frame time, control step) measured in the same run.

use std::time::{Duration, Instant};

use criterion::{black_box, BenchmarkId, Criterion};
use rand::SeedableRng;
use tether_sim::{CameraId, CameraRig, Scene, Sim, Twist4};

/// Seconds of simulated time per control step (the paper's 5 Hz).
const CONTROL: f64 = 0.2;

/// The default 3-clip task with `segments` segments (the cord's length adjusted where needed
/// to keep segments within 6.5-12 mm), cord grasped, wrist/side cameras at `res` pixels.
fn sim_with(segments: usize, res: usize) -> Sim {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut scene = Scene::sample_layout(3, &mut rng);
    scene.cord.params.segments = segments;
    scene.cord.params.length =
        (scene.cord.params.length / segments as f64).clamp(0.0065, 0.012) * segments as f64;
    scene.cameras = CameraRig::default_with_resolution(res, res);
    let scene = scene.with_grasp_at(0.4);
    let mut sim = Sim::new(scene, 7).expect("bench scene");
    sim.step_for(0.5);
    sim
}

/// One control step: a twist command held for 0.2 s of physics.
fn control_step(sim: &mut Sim, k: &mut u64) {
    *k += 1;
    let a = *k as f64 * 0.7;
    sim.command_twist(Twist4::new(
        0.08 * a.cos(),
        0.08 * a.sin(),
        0.02 * (0.3 * a).sin(),
        0.2,
    ));
    sim.step_for(CONTROL);
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("physics_control_step_0.2s");
    for segments in [40, 80, 84, 160] {
        let mut sim = sim_with(segments, 128);
        let mut k = 0;
        g.bench_with_input(BenchmarkId::from_parameter(segments), &segments, |b, _| {
            b.iter(|| control_step(&mut sim, &mut k))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("render_one_camera");
    for res in [64, 128, 256] {
        let mut sim = sim_with(80, res);
        let mut img = tether_sim::Image::new(res, res);
        g.bench_with_input(BenchmarkId::from_parameter(res), &res, |b, _| {
            b.iter(|| sim.render_into(black_box(CameraId::Wrist45), &mut img))
        });
    }
    g.finish();
    let mut sim = sim_with(80, 128);
    let mut k = 0;
    c.bench_function("control_step_plus_four_cameras_128", |b| {
        b.iter(|| {
            control_step(&mut sim, &mut k);
            black_box(sim.render_all());
        })
    });
}

/// Fastest and median wall time of `f` over `n` runs. Both are printed: on a shared virtual
/// machine the same run takes up to twice as long from one second to the next (session 29:
/// 3.3-8.3 us per substep over 40 runs of one binary, nothing else running, no steal time
/// reported), so the fastest run estimates what the code costs on an unloaded core and the
/// median what this machine gave at the time.
fn timings(n: usize, mut f: impl FnMut()) -> (Duration, Duration) {
    let mut t: Vec<Duration> = (0..n)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed()
        })
        .collect();
    t.sort();
    (t[0], t[n / 2])
}

fn summary() {
    println!("\n== tether-sim summary (one core, this run; fastest and median of the runs) ==");
    println!("physics, 3 clips, cord grasped and moving:");
    println!(
        "{:>9} {:>12} {:>22} {:>16}",
        "segments", "seg length", "us/substep best/med", "RTF best/med"
    );
    for segments in [40, 80, 84, 160] {
        let mut sim = sim_with(segments, 128);
        let mut k = 0;
        let substeps = (CONTROL / sim.substep()).round();
        let seg_len = sim.cable().rest;
        let (best, med) = timings(41, || control_step(&mut sim, &mut k));
        println!(
            "{segments:>9} {:>10.2}mm {:>10.2} / {:>9.2} {:>7.0}x / {:>5.0}x",
            seg_len * 1e3,
            best.as_secs_f64() * 1e6 / substeps,
            med.as_secs_f64() * 1e6 / substeps,
            CONTROL / best.as_secs_f64(),
            CONTROL / med.as_secs_f64(),
        );
    }
    {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut sim = Sim::new(Scene::sample_layout(3, &mut rng), 7).expect("bench scene");
        sim.step_for(0.5);
        let substeps = (CONTROL / sim.substep()).round();
        let (best, med) = timings(41, || sim.step_for(CONTROL));
        println!(
            "{:>9} {:>10.2}mm {:>10.2} / {:>9.2} {:>7.0}x / {:>5.0}x   (cord at rest on the table, gripper away)",
            sim.cable().len() - 1,
            sim.cable().rest * 1e3,
            best.as_secs_f64() * 1e6 / substeps,
            med.as_secs_f64() * 1e6 / substeps,
            CONTROL / best.as_secs_f64(),
            CONTROL / med.as_secs_f64(),
        );
    }
    println!("rendering (wrist45 view; the top camera is twice the wrist resolution):");
    println!("{:>9} {:>22}", "pixels", "ms/frame best/med");
    for res in [64, 128, 256] {
        let mut sim = sim_with(80, res);
        let mut img = tether_sim::Image::new(res, res);
        let (best, med) = timings(31, || sim.render_into(CameraId::Wrist45, &mut img));
        println!(
            "{:>9} {:>10.3} / {:>9.3}",
            format!("{res}x{res}"),
            best.as_secs_f64() * 1e3,
            med.as_secs_f64() * 1e3
        );
    }
    let mut sim = sim_with(80, 128);
    let mut k = 0;
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let (t, tm) = timings(15, || {
        control_step(&mut sim, &mut k);
        black_box(sim.render_all());
    });
    let (phys, physm) = timings(15, || control_step(&mut sim, &mut k));
    let (cams, camsm) = timings(15, || {
        black_box(sim.render_all());
    });
    println!(
        "one 0.2 s control step + four cameras (128 wrist/side, 256 top): best {:.2} ms (physics {:.2}, cameras {:.2}), median {:.2} ms (physics {:.2}, cameras {:.2})",
        ms(t), ms(phys), ms(cams), ms(tm), ms(physm), ms(camsm)
    );
}

fn main() {
    let mut c = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    benches(&mut c);
    c.final_summary();
    summary();
}
