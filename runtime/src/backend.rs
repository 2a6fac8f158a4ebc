//! Hardware backends: the host's implementation of what plugins may do. The simulator is the
//! default; a real arm implements the same `Backend` trait without changing any plugin.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tether_sim::{CameraId, Pose4, Sim, Twist4 as SimTwist};
use tether_skill_api::host::HostHardware;
use tether_skill_api::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Pose, SkillError, Tensor,
    Twist4,
};

use crate::blackboard::Blackboard;
use crate::perception::Perception;
use crate::safety::{check_target, check_twist, gripper_to_base};
use crate::task::Task;

/// Control period of primitives that send twists (s): the paper's 5 Hz.
pub const CONTROL_PERIOD: f64 = 0.2;

/// Time the laid cord is given to come to rest before an episode starts (s): a freshly laid
/// curve springs open by several centimetres in the first half second.
pub const SETTLE_TIME: f64 = 2.0;

/// What the scheduler needs from a backend beyond what plugins see.
pub trait Backend: HostHardware {
    /// Stops the arm at once (zero twist): after any error or panic.
    fn stop_arm(&mut self);
    /// Sets the clip the primitives work on.
    fn set_current_clip(&mut self, index: usize);
    /// Per clip, whether the cable is routed through it: the simulator knows; on a robot an
    /// operator says (`None` until asked).
    fn judge(&self) -> Option<Vec<bool>>;
    /// Seconds since the episode started.
    fn elapsed(&self) -> f64;
    /// TCP speed now (m/s).
    fn tcp_speed(&self) -> f64;
    /// A fingerprint of the backend's full state, for replay checks (`None` on a robot).
    fn state_digest(&self) -> Option<String>;
    /// Brings the blackboard up to date with the world: encodes the cameras the loaded models
    /// need if anything moved since the last call. The scheduler calls it before every
    /// decision and tick, so plugins see the features of the frame they act on.
    fn refresh_perception(&mut self) -> Result<(), SkillError> {
        Ok(())
    }
}

/// The simulator as a backend.
pub struct SimBackend {
    sim: Sim,
    task: Task,
    estimates: Vec<ClipEstimate>,
    current_clip: usize,
    rng: ChaCha8Rng,
    frames: [u64; 4],
    /// Commands the safety layer refused or changed, for the episode record.
    pub safety_events: Vec<String>,
    /// Encoder features plugins may read.
    pub blackboard: Blackboard,
    perception: Option<Perception>,
}

impl SimBackend {
    /// A backend over `sim` for `task`; `seed` drives the clip estimation error and the
    /// randomness handed to plugins. The cord is first left to come to rest.
    pub fn new(mut sim: Sim, task: &Task, seed: u64) -> Self {
        sim.step_for(SETTLE_TIME);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe57);
        let est = &task.file.estimation;
        let pos = Normal::new(0.0, est.position_sigma.max(0.0))
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"));
        let yaw = Normal::new(0.0, est.yaw_sigma_deg.max(0.0).to_radians())
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"));
        let estimates = task
            .file
            .clips
            .iter()
            .map(|c| ClipEstimate {
                position: [c.x + pos.sample(&mut rng), c.y + pos.sample(&mut rng), 0.0],
                yaw: c.yaw_deg.to_radians() + yaw.sample(&mut rng),
                marker: c.marker.rgb().unwrap_or([255, 255, 255]),
            })
            .collect();
        Self {
            sim,
            task: task.clone(),
            estimates,
            current_clip: 0,
            rng,
            frames: [0; 4],
            safety_events: Vec::new(),
            blackboard: Blackboard::default(),
            perception: None,
        }
    }

    /// The same backend with models: the encoder fills the blackboard and plugins may `infer`.
    pub fn with_perception(mut self, perception: Perception) -> Self {
        self.perception = Some(perception.fork());
        self
    }

    /// The simulation (for evaluation and recording).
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
                "no camera {name:?}; cameras are wrist45, wrist225, top, side"
            ))
        })
    }

    fn refuse(&mut self, what: String) -> SkillError {
        self.sim.stop();
        tracing::warn!(refused = %what, "safety");
        self.safety_events.push(what.clone());
        SkillError::hardware(what)
    }
}

fn to_pose(p: &Pose4) -> Pose {
    Pose::from_xyz_yaw(p.position.x, p.position.y, p.position.z, p.yaw)
}

impl HostHardware for SimBackend {
    fn tcp_pose(&self) -> Pose {
        to_pose(&self.sim.tcp_pose())
    }

    fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError> {
        let tcp = self.sim.tcp_pose();
        let (linear, yaw_rate) =
            gripper_to_base(&tcp.isometry(), [twist.vx, twist.vy, twist.vz, twist.wz]);
        let position = [tcp.position.x, tcp.position.y, tcp.position.z];
        match check_twist(
            linear,
            yaw_rate,
            position,
            CONTROL_PERIOD,
            &self.task.file.limits,
            &self.task.file.workspace,
        ) {
            Ok(c) => {
                if c.clamped {
                    self.safety_events.push(format!(
                        "twist {twist:?} clamped to {:?}, {:.3}",
                        c.linear, c.yaw_rate
                    ));
                }
                self.sim.command_twist(SimTwist::new(
                    c.linear[0],
                    c.linear[1],
                    c.linear[2],
                    c.yaw_rate,
                ));
                self.sim.step_for(CONTROL_PERIOD);
                Ok(())
            }
            Err(r) => Err(self.refuse(r.to_string())),
        }
    }

    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        if let Err(r) = check_target(pose.position, &self.task.file.workspace) {
            return Err(self.refuse(r.to_string()));
        }
        let yaw = pose.yaw();
        if !yaw.is_finite() {
            return Err(self.refuse(format!("non-finite orientation {:?}", pose.orientation)));
        }
        self.sim.move_to(Pose4::new(
            pose.position[0],
            pose.position[1],
            pose.position[2],
            yaw,
        ));
        if self.sim.settle_motion(10.0) {
            Ok(())
        } else {
            self.sim.stop();
            Err(SkillError::hardware(format!(
                "move to {:?} did not finish within 10 s",
                pose.position
            )))
        }
    }

    fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        match command {
            GripperCommand::Open => self.sim.open_gripper(),
            GripperCommand::Close => self.sim.close_gripper(),
        }
        self.sim.settle_motion(2.0);
        Ok(())
    }

    fn holding(&self) -> bool {
        self.sim.holding()
    }

    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let id = Self::camera(camera)?;
        let img = self.sim.render(id);
        let k = CameraId::ALL.iter().position(|c| *c == id).unwrap_or(0);
        self.frames[k] += 1;
        Ok(Image {
            width: img.width as u32,
            height: img.height as u32,
            data: img.data.into(),
            camera: camera.into(),
            frame_id: self.frames[k],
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

    fn current_clip(&self) -> usize {
        self.current_clip
    }

    fn clip(&self, index: usize) -> Option<ClipEstimate> {
        self.estimates.get(index).copied()
    }

    fn clip_count(&self) -> usize {
        self.estimates.len()
    }

    fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError> {
        let clips = &self.sim.truth().clips;
        let c = clips
            .get(index)
            .ok_or_else(|| SkillError::unavailable(format!("no clip {index}")))?;
        Ok(ClipEstimate {
            position: [c.position.x, c.position.y, c.position.z],
            yaw: c.yaw,
            marker: self.estimates.get(index).map_or([255; 3], |e| e.marker),
        })
    }

    fn random_unit(&mut self) -> f64 {
        self.rng.gen::<f64>()
    }

    fn features(&self, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        self.blackboard.get(camera, frame_id)
    }

    fn infer(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        match &self.perception {
            Some(p) => p.infer(model, inputs),
            None => Err(SkillError::unavailable(format!(
                "no models are loaded (asked for {model:?}); give the task a `models` directory or pass --models DIR"
            ))),
        }
    }

    fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        match &self.perception {
            Some(p) => p.manifest_toml(model),
            None => Err(SkillError::unavailable(format!(
                "no models are loaded (asked for {model:?}); give the task a `models` directory or pass --models DIR"
            ))),
        }
    }

    fn log(&self, message: &str) {
        tracing::info!(target: "plugin", "{message}");
    }
}

impl Backend for SimBackend {
    fn refresh_perception(&mut self) -> Result<(), SkillError> {
        let Some(mut p) = self.perception.take() else {
            return Ok(());
        };
        let stamp = self.sim.steps();
        let mut board = std::mem::take(&mut self.blackboard);
        let r = p.refresh(stamp, &mut |camera| self.capture(camera), &mut board);
        self.blackboard = board;
        self.perception = Some(p);
        r
    }

    fn stop_arm(&mut self) {
        self.sim.stop();
        // Let the controller brake to rest so the arm is stopped, not merely told to stop.
        let end = self.sim.time() + 1.0;
        while self.sim.tcp_velocity().linear.norm() > 1e-6 && self.sim.time() < end {
            self.sim.step();
        }
    }

    fn set_current_clip(&mut self, index: usize) {
        self.current_clip = index;
    }

    fn judge(&self) -> Option<Vec<bool>> {
        Some(self.sim.truth().routed)
    }

    fn elapsed(&self) -> f64 {
        self.sim.time()
    }

    fn tcp_speed(&self) -> f64 {
        self.sim.tcp_velocity().linear.norm()
    }

    fn state_digest(&self) -> Option<String> {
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
        Some(format!("{h:016x}"))
    }
}
