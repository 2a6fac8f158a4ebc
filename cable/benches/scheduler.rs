//! The scheduler's own overhead per control tick: a primitive ticked through the plugin ABI
//! (trait objects, panic guard, lent hardware, safety layer) against the same primitive logic
//! and safety layer called directly. `cargo bench -p tether-cable --bench scheduler` (here because
//! the simulator backend is the cable cell's)..
//!
//! Two backends: a null one (no physics: the pure overhead), and the simulator (what a real
//! control tick costs, where the ratio matters).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::Criterion;
use tether_runtime::backends::NullBackend;
use tether_runtime::context::HostContext;
use tether_runtime::scheduler::Calls;
use tether_runtime::task::Task;
use tether_runtime::watchdog::{lock, Shared};
use tether_skill_api::host::{HostHardware, PrimitiveHandle};
use tether_skill_api::{Hardware, Pose, Primitive, SkillError, Status, Twist4};

/// The benchmark primitive's logic: a small periodic twist, as a learned policy would send.
fn wave_twist(tick: u64) -> Twist4 {
    let a = tick as f64 * 0.3;
    Twist4 {
        vx: 0.02 * a.cos(),
        vy: 0.02 * a.sin(),
        vz: 0.0,
        wz: 0.05,
    }
}

struct Wave {
    tick: u64,
}

impl Primitive for Wave {
    const NAME: &'static str = "wave";
    const DESCRIPTION: &'static str = "a small periodic twist";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(Wave { tick: 0 })
    }
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        self.tick += 1;
        hw.send_twist(wave_twist(self.tick))?;
        Ok(Status::Running)
    }
}

fn task() -> Task {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/tasks/three_clips_a.toml");
    tether_cable::cell::load(&path).expect("shipped task")
}

/// The host context over the null backend: everything the host does for a twist, no physics.
fn null_hw() -> HostContext {
    let start = Pose::from_xyz_yaw(0.0, 0.0, 0.1, 0.4);
    HostContext::new(Box::new(NullBackend::new(start)), &task(), 1)
}

fn sim_hw() -> HostContext {
    tether_runtime::backends::context(&task(), 1, Some("sim")).expect("sim")
}

/// One tick through the ABI on this thread, with its tick span.
fn abi_tick(p: &mut PrimitiveHandle, hw: &mut dyn HostHardware) {
    let _t = tracing::trace_span!("tick").entered();
    black_box(p.tick(hw).expect("tick"));
}

/// One tick the way the scheduler runs it: through the ABI on the plugin thread under the
/// watchdog, its hardware requests served back on this thread.
fn watched_tick(p: &Shared<PrimitiveHandle>, calls: &mut Calls, hw: &mut HostContext) {
    let _t = tracing::trace_span!("tick").entered();
    let p = p.clone();
    black_box(
        calls
            .call(hw, move |h| lock(&p).tick(h))
            .expect("in time")
            .expect("tick"),
    );
}

/// The same logic and safety, called directly.
fn direct_tick(state: &mut u64, hw: &mut dyn HostHardware) {
    *state += 1;
    hw.send_twist(wave_twist(*state)).expect("twist");
    black_box(Status::Running);
}

fn median(n: usize, mut f: impl FnMut()) -> Duration {
    let mut t: Vec<Duration> = (0..n)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed()
        })
        .collect();
    t.sort();
    t[n / 2]
}

fn main() {
    let mut c = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let mut hw = null_hw();
    let mut handle = PrimitiveHandle::in_process(Wave { tick: 0 });
    let shared: Shared<PrimitiveHandle> =
        std::sync::Arc::new(std::sync::Mutex::new(PrimitiveHandle::in_process(Wave {
            tick: 0,
        })));
    let mut calls = Calls::start(Duration::from_secs(1)).expect("plugin thread");
    c.bench_function("tick_null_backend/watched", |b| {
        b.iter(|| watched_tick(&shared, &mut calls, &mut hw))
    });
    c.bench_function("tick_null_backend/abi", |b| {
        b.iter(|| abi_tick(&mut handle, &mut hw))
    });
    let mut s = 0u64;
    c.bench_function("tick_null_backend/direct", |b| {
        b.iter(|| direct_tick(&mut s, &mut hw))
    });
    c.final_summary();

    // Side by side in one run: batches of 2,000 null ticks, then 0.2 s simulator ticks.
    let batch = 2_000;
    let per = |d: Duration| d.as_secs_f64() / batch as f64;
    let watched = per(median(21, || {
        (0..batch).for_each(|_| watched_tick(&shared, &mut calls, &mut hw))
    }));
    let abi = per(median(21, || {
        (0..batch).for_each(|_| abi_tick(&mut handle, &mut hw))
    }));
    let direct = per(median(21, || {
        (0..batch).for_each(|_| direct_tick(&mut s, &mut hw))
    }));
    // Two identical simulations fed identical twists, ticked in alternation so that machine
    // noise hits both alike; each tick holds for its control period.
    let (mut sim_a, mut sim_b) = (sim_hw(), sim_hw());
    let shared_sim: Shared<PrimitiveHandle> =
        std::sync::Arc::new(std::sync::Mutex::new(PrimitiveHandle::in_process(Wave {
            tick: 0,
        })));
    let mut state_b = 0u64;
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..41 {
        let t = Instant::now();
        watched_tick(&shared_sim, &mut calls, &mut sim_a);
        sim_a.wait_period();
        ta.push(t.elapsed());
        let t = Instant::now();
        direct_tick(&mut state_b, &mut sim_b);
        sim_b.wait_period();
        tb.push(t.elapsed());
    }
    ta.sort();
    tb.sort();
    let (watched_sim, direct_sim) = (ta[20].as_secs_f64(), tb[20].as_secs_f64());
    assert_eq!(
        sim_a.state_digest(),
        sim_b.state_digest(),
        "both paths must do the same work"
    );
    println!("\n== scheduler overhead per control tick (this run) ==");
    println!(
        "null backend:      direct {:.3} us; through the ABI {:.3} us (ratio {:.2}); on the plugin thread under the watchdog {:.3} us (ratio {:.2})",
        direct * 1e6,
        abi * 1e6,
        abi / direct,
        watched * 1e6,
        watched / direct
    );
    println!(
        "simulator (0.2 s): watched {:.3} ms, direct {:.3} ms, ratio {:.4} (the watchdog's {:.1} us against a {:.2} ms tick)",
        watched_sim * 1e3,
        direct_sim * 1e3,
        watched_sim / direct_sim,
        (watched - direct) * 1e6,
        direct_sim * 1e3
    );
}
