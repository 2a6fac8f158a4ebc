//! The scheduler's own overhead per control tick: a primitive ticked through the plugin ABI
//! (trait objects, panic guard, lent hardware, safety layer) against the same primitive logic
//! and safety layer called directly. `cargo bench -p tether-runtime --bench scheduler`.
//!
//! Two backends: a null one (no physics: the pure overhead), and the simulator (what a real
//! control tick costs, where the ratio matters).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::Criterion;
use tether_runtime::backend::{Backend, SimBackend};
use tether_runtime::safety::{check_twist, gripper_to_base};
use tether_runtime::task::{Limits, Task, Workspace};
use tether_skill_api::host::{HostHardware, PrimitiveHandle};
use tether_skill_api::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Hardware, Image, Pose, Primitive,
    SkillError, Status, Twist4,
};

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
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        self.tick += 1;
        hw.send_twist(wave_twist(self.tick))?;
        Ok(Status::Running)
    }
}

/// Hardware that does everything the host does for a twist except move anything.
struct NullHardware {
    pose: nalgebra::Isometry3<f64>,
    limits: Limits,
    workspace: Workspace,
}

impl HostHardware for NullHardware {
    fn tcp_pose(&self) -> Pose {
        Pose::from_isometry(&self.pose)
    }
    fn send_twist(&mut self, t: Twist4) -> Result<(), SkillError> {
        let (v, w) = gripper_to_base(&self.pose, [t.vx, t.vy, t.vz, t.wz]);
        let p = self.pose.translation.vector;
        let c = check_twist(v, w, [p.x, p.y, p.z], 0.2, &self.limits, &self.workspace)
            .map_err(|e| SkillError::hardware(e.to_string()))?;
        black_box(c);
        Ok(())
    }
    fn move_to(&mut self, _: Pose) -> Result<(), SkillError> {
        Ok(())
    }
    fn gripper(&mut self, _: GripperCommand) -> Result<(), SkillError> {
        Ok(())
    }
    fn holding(&self) -> bool {
        true
    }
    fn capture(&mut self, _: &str) -> Result<Image, SkillError> {
        Err(SkillError::unavailable("null"))
    }
    fn calibration(&self, _: &str) -> Result<CameraCalibration, SkillError> {
        Err(SkillError::unavailable("null"))
    }
    fn current_clip(&self) -> usize {
        0
    }
    fn clip(&self, _: usize) -> Option<ClipEstimate> {
        None
    }
    fn clip_count(&self) -> usize {
        0
    }
    fn privileged_clip_pose(&self, _: usize) -> Result<ClipEstimate, SkillError> {
        Err(SkillError::unavailable("null"))
    }
    fn random_unit(&mut self) -> f64 {
        0.5
    }
    fn features(&self, _: &str, _: Option<u64>) -> Option<Features> {
        None
    }
    fn log(&self, _: &str) {}
}

fn null_hw() -> NullHardware {
    NullHardware {
        pose: nalgebra::Isometry3::translation(0.0, 0.0, 0.1)
            * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.4),
        limits: Limits::default(),
        workspace: Workspace::default(),
    }
}

fn sim_hw() -> SimBackend {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/tasks/three_clips_a.toml");
    let task = Task::load(&path).expect("shipped task");
    let sim = tether_sim::Sim::new(task.scene(1).expect("scene"), 1).expect("sim");
    SimBackend::new(sim, &task, 1)
}

/// One tick the way the scheduler runs it: through the ABI, with its tick span.
fn abi_tick(p: &mut PrimitiveHandle, hw: &mut dyn HostHardware) {
    let _t = tracing::trace_span!("tick").entered();
    black_box(p.tick(hw).expect("tick"));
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
    c.bench_function("tick_null_backend/abi", |b| {
        b.iter(|| abi_tick(&mut handle, &mut hw))
    });
    let mut s = 0u64;
    c.bench_function("tick_null_backend/direct", |b| {
        b.iter(|| direct_tick(&mut s, &mut hw))
    });
    c.final_summary();

    // Side by side in one run: batches of 10,000 null ticks, then 0.2 s simulator ticks.
    let batch = 10_000;
    let abi = median(21, || {
        (0..batch).for_each(|_| abi_tick(&mut handle, &mut hw))
    })
    .as_secs_f64()
        / batch as f64;
    let direct = median(21, || (0..batch).for_each(|_| direct_tick(&mut s, &mut hw))).as_secs_f64()
        / batch as f64;
    // Two identical simulations fed identical twists, ticked in alternation so that machine
    // noise hits both alike.
    let (mut sim_a, mut sim_b) = (sim_hw(), sim_hw());
    let mut handle_sim = PrimitiveHandle::in_process(Wave { tick: 0 });
    let mut state_b = 0u64;
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..41 {
        let t = Instant::now();
        abi_tick(&mut handle_sim, &mut sim_a);
        ta.push(t.elapsed());
        let t = Instant::now();
        direct_tick(&mut state_b, &mut sim_b);
        tb.push(t.elapsed());
    }
    ta.sort();
    tb.sort();
    let (abi_sim, direct_sim) = (ta[20].as_secs_f64(), tb[20].as_secs_f64());
    assert_eq!(
        sim_a.state_digest(),
        sim_b.state_digest(),
        "both paths must do the same work"
    );
    println!("\n== scheduler overhead per control tick (this run) ==");
    println!("null backend:      through the ABI {:.3} us, direct {:.3} us, overhead {:.3} us, ratio {:.2}", abi * 1e6, direct * 1e6, (abi - direct) * 1e6, abi / direct);
    println!(
        "simulator (0.2 s): through the ABI {:.3} ms, direct {:.3} ms, ratio {:.4} (the ABI's {:.3} us against a {:.2} ms tick)",
        abi_sim * 1e3,
        direct_sim * 1e3,
        abi_sim / direct_sim,
        (abi - direct) * 1e6,
        direct_sim * 1e3
    );
}
