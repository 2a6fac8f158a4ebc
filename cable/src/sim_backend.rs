//! The simulator as a backend: the work cell of `tether-sim` behind the hardware calls, plus
//! the simulator-only extras (truth, verdict, digest).

use tether_sim::{CameraId, Pose4, Sim, Twist4 as SimTwist};
use tether_skill_api::{CameraCalibration, ClipEstimate, GripperCommand, Image, Pose, SkillError};

use tether_runtime::backend::{Backend, Simulated};

/// Time the laid cord is given to come to rest before an episode starts (s): a freshly laid
/// curve springs open by several centimetres in the first half second.
pub const SETTLE_TIME: f64 = 2.0;

/// Braking time `stop` allows before it returns (s).
const STOP_TIME: f64 = 1.0;

/// The simulator behind the hardware calls.
pub struct SimHardware {
    sim: Sim,
    markers: Vec<[u8; 3]>,
    start: f64,
}

impl SimHardware {
    /// A backend over `sim`; the cord is first left to come to rest for [`SETTLE_TIME`].
    /// `markers` are the clips' marker colours (reported with their true poses).
    pub fn new(mut sim: Sim, markers: Vec<[u8; 3]>) -> Self {
        sim.step_for(SETTLE_TIME);
        let start = sim.time();
        Self {
            sim,
            markers,
            start,
        }
    }

    /// The simulation (for demonstrators and evaluation protocols, which may see the truth).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The simulation, mutably (rendering outside an episode).
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    fn camera(name: &str) -> Result<CameraId, SkillError> {
        CameraId::from_name(name).ok_or_else(|| {
            SkillError::unavailable(format!(
                "no camera {name:?}; the simulator's cameras are wrist45, wrist225, top, side"
            ))
        })
    }
}

fn to_pose(p: &Pose4) -> Pose {
    Pose::from_xyz_yaw(p.position.x, p.position.y, p.position.z, p.yaw)
}

impl Backend for SimHardware {
    fn name(&self) -> &str {
        "sim"
    }

    fn tcp_pose(&self) -> Pose {
        to_pose(&self.sim.tcp_pose())
    }

    fn tcp_speed(&self) -> f64 {
        self.sim.tcp_velocity().linear.norm()
    }

    fn command_twist(&mut self, linear: [f64; 3], yaw_rate: f64) -> Result<(), SkillError> {
        self.sim
            .command_twist(SimTwist::new(linear[0], linear[1], linear[2], yaw_rate));
        Ok(())
    }

    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        let yaw = pose.yaw();
        let [x, y, z] = pose.position;
        if !(x.is_finite() && y.is_finite() && z.is_finite() && yaw.is_finite()) {
            return Err(SkillError::hardware(format!(
                "non-finite move target {pose:?}"
            )));
        }
        self.sim.move_to(Pose4::new(x, y, z, yaw));
        Ok(())
    }

    fn command_gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        match command {
            GripperCommand::Open => self.sim.open_gripper(),
            GripperCommand::Close => self.sim.close_gripper(),
        }
        Ok(())
    }

    fn motion_done(&self) -> bool {
        self.sim.arm_idle() && self.sim.gripper_idle()
    }

    fn holding(&self) -> bool {
        self.sim.holding()
    }

    fn cameras(&self) -> Vec<String> {
        CameraId::ALL.iter().map(|c| c.name().to_string()).collect()
    }

    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let id = Self::camera(camera)?;
        let img = self.sim.render(id);
        Ok(Image {
            width: img.width as u32,
            height: img.height as u32,
            data: img.data,
            camera: camera.into(),
            frame_id: 0,
            time: 0.0,
        })
    }

    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        let m = self.sim.camera_model(Self::camera(camera)?);
        let k = m.intrinsics;
        let iso = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(m.position),
            nalgebra::UnitQuaternion::from_rotation_matrix(&m.rotation),
        );
        Ok(CameraCalibration {
            intrinsics: [k.fx, k.fy, k.cx, k.cy],
            size: [k.width as u32, k.height as u32],
            camera_to_base: Pose::from_isometry(&iso),
        })
    }

    fn stop(&mut self) {
        self.sim.stop();
        // Let the controller brake to rest so the arm is stopped, not merely told to stop.
        let end = self.sim.time() + STOP_TIME;
        while self.sim.tcp_velocity().linear.norm() > 1e-6 && self.sim.time() < end {
            self.sim.step();
        }
    }

    fn now(&self) -> f64 {
        self.sim.time() - self.start
    }

    fn wait_until(&mut self, t: f64) {
        // Whole substeps, rounded as `Sim::step_for` rounds: waiting for `now + d` takes the
        // same substeps as stepping for `d`.
        let end = self.start + t - 0.5 * self.sim.substep();
        while self.sim.time() < end {
            self.sim.step();
        }
    }

    fn wait_motion(&mut self, timeout: f64) -> bool {
        self.sim.settle_motion(timeout)
    }

    fn world_stamp(&self) -> u64 {
        self.sim.steps()
    }

    fn max_deceleration(&self) -> f64 {
        self.sim.scene().arm.max_accel
    }

    fn simulator(&self) -> Option<&dyn Simulated> {
        Some(self)
    }
}

impl Simulated for SimHardware {
    fn true_clip(&self, index: usize) -> Option<ClipEstimate> {
        let c = self.sim.truth().clips.get(index).copied()?;
        Some(ClipEstimate {
            position: [c.position.x, c.position.y, c.position.z],
            yaw: c.yaw,
            marker: self.markers.get(index).copied().unwrap_or([255; 3]),
        })
    }

    fn judge(&self) -> Vec<bool> {
        self.sim.truth().routed
    }

    fn digest(&self) -> String {
        // FNV-1a over the exact bits of the cord and TCP: equal only for bit-identical states.
        let mut h: u64 = 0xcbf29ce484222325;
        let tcp = self.sim.tcp_pose();
        let bits = self
            .sim
            .cable()
            .x
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .chain([tcp.position.x, tcp.position.y, tcp.position.z, tcp.yaw]);
        for b in bits.flat_map(|v| v.to_bits().to_le_bytes()) {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
        format!("{h:016x}")
    }
}

/// The simulation behind a host context, when its backend is the simulator.
pub fn sim_of(ctx: &tether_runtime::context::HostContext) -> Option<&Sim> {
    ctx.backend_as::<SimHardware>().map(SimHardware::sim)
}
