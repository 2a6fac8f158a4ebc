//! The host context: everything a plugin relies on that is not hardware, owned once by the
//! host for every backend. The safety layer (frame mapping, NaN and range rejection, speed
//! clamp, workspace box), the seeded generator, the clip estimates and the current stage,
//! frame numbering, the blackboard and perception, models (`infer`), and logging.
//!
//! Plugins see it as the `HostHardware` they are lent; the scheduler drives its clock.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tether_skill_api::host::HostHardware;
use tether_skill_api::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Level, Pose, SkillError,
    Tensor, Twist4,
};

use crate::backend::Backend;
use crate::blackboard::Blackboard;
use crate::perception::Perception;
use crate::safety::{check_target, check_twist, gripper_to_base};
use crate::task::{Limits, Task, Workspace};

/// Control period of primitives that send twists (s): the paper's 5 Hz.
pub const CONTROL_PERIOD: f64 = 0.2;

/// Longest a blocking `move_to` may take before it fails (s).
pub const MOVE_TIMEOUT: f64 = 10.0;

/// Longest the fingers may take to open or close (s).
pub const GRIPPER_TIMEOUT: f64 = 2.0;

/// The host's side of every plugin call, over any backend.
pub struct HostContext {
    limits: Limits,
    workspace: Workspace,
    period: f64,
    estimates: Vec<ClipEstimate>,
    current_clip: usize,
    rng: ChaCha8Rng,
    frames: HashMap<String, u64>,
    refusals: u64,
    /// Commands the safety layer refused or changed, for the episode record.
    pub safety_events: Vec<String>,
    /// Encoder features plugins may read.
    pub blackboard: Blackboard,
    perception: Option<Perception>,
    perceived: Option<u64>,
    backend: Box<dyn Backend>,
}

impl HostContext {
    /// A context over `backend` for `task`; `seed` drives the clip estimation error and the
    /// randomness handed to plugins.
    pub fn new(backend: Box<dyn Backend>, task: &Task, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe57);
        let est = &task.file.estimation;
        let pos = Normal::new(0.0, est.position_sigma.max(0.0))
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"));
        let yaw = Normal::new(0.0, est.yaw_sigma_deg.max(0.0).to_radians())
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sigma"));
        let estimates = task
            .targets
            .iter()
            .map(|t| ClipEstimate {
                position: [
                    t.position[0] + pos.sample(&mut rng),
                    t.position[1] + pos.sample(&mut rng),
                    t.position[2],
                ],
                yaw: t.yaw + yaw.sample(&mut rng),
                marker: t.marker,
            })
            .collect();
        Self {
            limits: task.file.limits.clone(),
            workspace: task.file.workspace.clone(),
            period: CONTROL_PERIOD,
            estimates,
            current_clip: 0,
            rng,
            frames: HashMap::new(),
            refusals: 0,
            safety_events: Vec::new(),
            blackboard: Blackboard::default(),
            perception: None,
            perceived: None,
            backend,
        }
    }

    /// The same context with models, where there are any: the encoder fills the blackboard
    /// and plugins may `infer`.
    pub fn with_perception(mut self, perception: Option<&Perception>) -> Self {
        self.set_perception(perception);
        self
    }

    /// Gives this context models (or takes them away), as [`Self::with_perception`].
    pub fn set_perception(&mut self, perception: Option<&Perception>) {
        self.perception = perception.map(Perception::fork);
    }

    /// The backend.
    pub fn backend(&self) -> &dyn Backend {
        &*self.backend
    }

    /// The backend as its concrete type, if it is a `T` (protocols that set up a simulated
    /// scene, demonstrators that watch the truth).
    pub fn backend_as<T: Backend + 'static>(&self) -> Option<&T> {
        (*self.backend).as_any().downcast_ref::<T>()
    }

    /// The backend as its concrete type, mutably.
    pub fn backend_as_mut<T: Backend + 'static>(&mut self) -> Option<&mut T> {
        (*self.backend).as_any_mut().downcast_mut::<T>()
    }

    /// The control period the scheduler ticks at (s).
    pub fn control_period(&self) -> f64 {
        self.period
    }

    /// The backend's clock (s).
    pub fn now(&self) -> f64 {
        self.backend.now()
    }

    /// Returns at `deadline` on the backend's clock: the scheduler's tick.
    pub fn wait_until(&mut self, deadline: f64) {
        self.backend.wait_until(deadline);
    }

    /// Waits one control period from now.
    pub fn wait_period(&mut self) {
        let t = self.backend.now() + self.period;
        self.backend.wait_until(t);
    }

    /// Stops the arm at once: after any error, refusal, timeout, or at the end of an episode.
    pub fn stop_arm(&mut self) {
        self.backend.stop();
    }

    /// TCP speed now (m/s).
    pub fn tcp_speed(&self) -> f64 {
        self.backend.tcp_speed()
    }

    /// A selector's direct action for one control period: the fingers are commanded without
    /// waiting for them, the twist goes through the safety layer.
    pub fn act(&mut self, twist: Twist4, grip: GripperCommand) -> Result<(), SkillError> {
        self.backend.command_gripper(grip)?;
        self.send_twist(twist)
    }

    /// Sets the clip (stage) the primitives work on.
    pub fn set_current_clip(&mut self, index: usize) {
        self.current_clip = index;
    }

    /// How many commands the safety layer has refused so far.
    pub fn refusals(&self) -> u64 {
        self.refusals
    }

    /// Per clip, whether it is routed, where the backend can tell (a simulator).
    pub fn judge(&self) -> Option<Vec<bool>> {
        self.backend.simulator().map(|s| s.judge())
    }

    /// The backend's fault that stopped the arm for the rest of the episode, if any.
    pub fn fault(&self) -> Option<String> {
        self.backend.fault()
    }

    /// A fingerprint of the backend's full state, where it has one (a simulator).
    pub fn state_digest(&self) -> Option<String> {
        self.backend.simulator().map(|s| s.digest())
    }

    /// Brings the blackboard up to date with the world: encodes the cameras the loaded models
    /// need if anything moved since the last call. The scheduler calls it before every
    /// decision and tick, so plugins see the features of the frame they act on.
    pub fn refresh_perception(&mut self) -> Result<(), SkillError> {
        let Some(mut p) = self.perception.take() else {
            return Ok(());
        };
        let stamp = self.backend.world_stamp();
        let r = if self.perceived == Some(stamp) {
            Ok(())
        } else {
            let mut board = std::mem::take(&mut self.blackboard);
            let r = p.refresh(&mut |camera| self.capture(camera), &mut board);
            self.blackboard = board;
            if r.is_ok() {
                self.perceived = Some(stamp);
            }
            r
        };
        self.perception = Some(p);
        r
    }

    /// Checks that the TCP is inside the workspace box (with a braking tolerance); outside
    /// it, the arm is stopped and the event recorded as a refusal. The scheduler calls it
    /// after every tick.
    pub fn check_inside(&mut self) -> Result<(), SkillError> {
        let p = self.backend.tcp_pose().position;
        let ws = &self.workspace;
        // A small tolerance for the controller's braking: the box check of each command
        // already keeps the commanded motion inside.
        const TOLERANCE: f64 = 0.002;
        if (0..3).any(|k| p[k] < ws.min[k] - TOLERANCE || p[k] > ws.max[k] + TOLERANCE) {
            return Err(self.refuse(format!(
                "the TCP at {p:.3?} left the workspace box {:?} to {:?}: arm stopped",
                ws.min, ws.max
            )));
        }
        Ok(())
    }

    fn refuse(&mut self, what: String) -> SkillError {
        self.backend.stop();
        self.refusals += 1;
        tracing::warn!(refused = %what, "safety");
        self.safety_events.push(what.clone());
        SkillError::hardware(what)
    }
}

/// The pose as an isometry, taking the backend's quaternion as the unit quaternion it is
/// (renormalising would change its last bits, and with them every replayed trajectory).
fn unit_isometry(p: &Pose) -> nalgebra::Isometry3<f64> {
    let [x, y, z, w] = p.orientation;
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(p.position[0], p.position[1], p.position[2]),
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, x, y, z)),
    )
}

impl HostHardware for HostContext {
    fn tcp_pose(&self) -> Pose {
        self.backend.tcp_pose()
    }

    fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError> {
        let tcp = self.backend.tcp_pose();
        let (linear, yaw_rate) = gripper_to_base(
            &unit_isometry(&tcp),
            [twist.vx, twist.vy, twist.vz, twist.wz],
        );
        match check_twist(
            linear,
            yaw_rate,
            tcp.position,
            self.period,
            self.backend.max_deceleration(),
            &self.limits,
            &self.workspace,
        ) {
            Ok(c) => {
                if c.clamped {
                    self.safety_events.push(format!(
                        "twist {twist:?} clamped to {:?}, {:.3}",
                        c.linear, c.yaw_rate
                    ));
                }
                self.backend.command_twist(c.linear, c.yaw_rate)
            }
            Err(r) => Err(self.refuse(r.to_string())),
        }
    }

    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.start_move(pose)?;
        if self.backend.wait_motion(MOVE_TIMEOUT) {
            Ok(())
        } else {
            self.backend.stop();
            Err(SkillError::hardware(format!(
                "move to {:?} did not finish within {MOVE_TIMEOUT} s",
                pose.position
            )))
        }
    }

    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        if let Err(r) = check_target(pose.position, &self.workspace) {
            return Err(self.refuse(r.to_string()));
        }
        if !pose.yaw().is_finite() {
            return Err(self.refuse(format!("non-finite orientation {:?}", pose.orientation)));
        }
        self.backend.start_move(pose)
    }

    fn move_done(&self) -> bool {
        self.backend.motion_done()
    }

    fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.backend.command_gripper(command)?;
        self.backend.wait_motion(GRIPPER_TIMEOUT);
        Ok(())
    }

    fn holding(&self) -> bool {
        self.backend.holding()
    }

    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let mut img = self.backend.capture(camera)?;
        let n = self.frames.entry(camera.to_string()).or_insert(0);
        *n += 1;
        img.frame_id = *n;
        img.time = self.backend.now();
        Ok(img)
    }

    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        self.backend.calibration(camera)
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
        let sim = self.backend.simulator().ok_or_else(|| {
            SkillError::unavailable(format!(
                "the {} backend has no privileged truth (only a simulator grants it)",
                self.backend.name()
            ))
        })?;
        let mut c = sim
            .true_clip(index)
            .ok_or_else(|| SkillError::unavailable(format!("no clip {index}")))?;
        if let Some(e) = self.estimates.get(index) {
            c.marker = e.marker;
        }
        Ok(c)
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

    fn infer_head(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        let Some(p) = &self.perception else {
            return Err(SkillError::unavailable(format!(
                "no models are loaded (asked for {model:?}); give the task a `models` directory or pass --models DIR"
            )));
        };
        let mut all = Vec::new();
        for (cam, enc) in p.head_cameras(model)? {
            let f = self.blackboard.get_from(&enc, &cam, None).ok_or_else(|| {
                SkillError::unavailable(format!(
                    "{model}: no features of camera {cam} from encoder {enc:?} on the blackboard (is that encoder model loaded?)"
                ))
            })?;
            let n = f.data.len() as i64;
            all.push(Tensor::new(&format!("features_{cam}"), &[1, n], f.data));
        }
        all.extend(inputs);
        p.infer(model, all)
    }

    fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        match &self.perception {
            Some(p) => p.manifest_toml(model),
            None => Err(SkillError::unavailable(format!(
                "no models are loaded (asked for {model:?}); give the task a `models` directory or pass --models DIR"
            ))),
        }
    }

    fn log(&self, level: Level, message: &str) {
        match level {
            Level::Error => tracing::error!(target: "plugin", "{message}"),
            Level::Warn => tracing::warn!(target: "plugin", "{message}"),
            Level::Info => tracing::info!(target: "plugin", "{message}"),
            Level::Debug => tracing::debug!(target: "plugin", "{message}"),
        }
    }

    fn now(&self) -> f64 {
        self.backend.now()
    }

    fn control_period(&self) -> f64 {
        self.period
    }
}
