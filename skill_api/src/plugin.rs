//! What a plugin author writes against: the `Primitive` and `Selector` traits and the
//! `Hardware` handle the host lends to every call.

use std::panic::{catch_unwind, AssertUnwindSafe};

use abi_stable::std_types::{RErr, ROk, ROption, RResult, RStr, RString};

use crate::abi::{
    DecisionAbi, DecisionAbi_NE, HardwareMut, PrimitiveAbi, SelectorAbi, SelectorViewAbi,
    TickStatusAbi, TickStatusAbi_NE,
};
use crate::types::{
    CameraCalibration, ClipEstimate, ErrorKind, Features, GripperCommand, Image, Pose, SkillError,
    TaskInfo, Tensor, Twist4,
};

/// The state of a primitive after a tick.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// Still working; tick again next control step.
    Running,
    /// Done, successfully by the primitive's own judgement.
    Succeeded,
    /// Gave up, with the reason.
    Failed(String),
}

/// What a selector decided.
#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    /// Run the primitive with this name.
    Run(String),
    /// Act directly for one control step (flat end-to-end policies).
    Act(Twist4, GripperCommand),
    /// The episode is over.
    Finish,
}

/// A primitive skill: created from its TOML table, then started and ticked by the scheduler.
pub trait Primitive: Send + 'static {
    /// Called once before the first tick.
    fn start(&mut self, _hw: &mut Hardware<'_>) -> Result<(), SkillError> {
        Ok(())
    }
    /// One control step.
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError>;
    /// Called when the scheduler stops the primitive early (budget, operator, error).
    fn abort(&mut self, _hw: &mut Hardware<'_>) {}
}

/// What a selector sees when it decides.
#[derive(Clone, Copy, Debug)]
pub struct SelectorView<'a> {
    /// Index of the current clip.
    pub clip_index: usize,
    /// Number of clips in the task.
    pub clip_count: usize,
    history: &'a [RString],
    /// Current TCP height (m).
    pub tcp_z: f64,
}

impl<'a> SelectorView<'a> {
    /// Primitives run for the current clip, oldest first (at most six).
    pub fn history(&self) -> impl ExactSizeIterator<Item = &'a str> + 'a {
        self.history.iter().map(|s| s.as_str())
    }
}

/// A selector policy: decides which primitive runs next.
pub trait Selector: Send + 'static {
    /// Called when an episode starts.
    fn reset(&mut self, _task: &TaskInfo) -> Result<(), SkillError> {
        Ok(())
    }
    /// The next decision.
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError>;
    /// How the last primitive it chose ended.
    fn observe_outcome(&mut self, _primitive: &str, _succeeded: bool) {}
}

/// The host's hardware, lent for one call. Every command goes through the host's safety
/// checks; a refused command comes back as an error.
pub struct Hardware<'a> {
    inner: HardwareMut<'a>,
}

impl<'a> Hardware<'a> {
    pub(crate) fn new(inner: HardwareMut<'a>) -> Self {
        Self { inner }
    }

    /// Current TCP pose (base frame).
    pub fn tcp_pose(&self) -> Pose {
        self.inner.tcp_pose()
    }
    /// Sends a gripper-frame twist for this control step.
    pub fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError> {
        self.inner.send_twist(twist).into_result()
    }
    /// Moves the TCP to `pose` and waits until it arrives.
    pub fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.inner.move_to(pose).into_result()
    }
    /// Opens or closes the fingers and waits until they stop.
    pub fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.inner.gripper(command).into_result()
    }
    /// Whether the fingers hold something.
    pub fn holding(&self) -> bool {
        self.inner.holding()
    }
    /// A fresh image from `camera`.
    pub fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        self.inner.capture(RStr::from_str(camera)).into_result()
    }
    /// The calibration of `camera`.
    pub fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        self.inner.calibration(RStr::from_str(camera)).into_result()
    }
    /// Index of the clip being routed.
    pub fn current_clip(&self) -> usize {
        self.inner.current_clip() as usize
    }
    /// Estimated pose of clip `index` (from the task file, with estimation error).
    pub fn clip(&self, index: usize) -> Option<ClipEstimate> {
        self.inner.clip(index as u32).into_option()
    }
    /// Number of clips.
    pub fn clip_count(&self) -> usize {
        self.inner.clip_count() as usize
    }
    /// The exact clip pose: a privileged capability only the simulator grants.
    pub fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError> {
        self.inner.privileged_clip_pose(index as u32).into_result()
    }
    /// A uniform random number in [0, 1) from the host's seeded generator (so that episodes
    /// replay exactly).
    pub fn random_unit(&mut self) -> f64 {
        self.inner.random_unit()
    }
    /// A standard normal sample from the host's seeded generator.
    pub fn random_normal(&mut self) -> f64 {
        // Box-Muller on two host uniforms.
        let u1 = self.random_unit().max(1e-300);
        let u2 = self.random_unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// The latest encoder features of `camera` on the host's blackboard, if any.
    pub fn features(&self, camera: &str) -> Option<Features> {
        self.inner
            .features(RStr::from_str(camera), ROption::RNone)
            .into_option()
    }
    /// The encoder features of frame `frame_id` of `camera`, if still on the blackboard.
    pub fn features_at(&self, camera: &str, frame_id: u64) -> Option<Features> {
        self.inner
            .features(RStr::from_str(camera), ROption::RSome(frame_id))
            .into_option()
    }
    /// Runs the host's model `model` (a manifest name, e.g. `route_head`) on `inputs` and
    /// returns its outputs. Models run in the host, so plugins need no ONNX Runtime of their own.
    pub fn infer(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        self.inner
            .infer(RStr::from_str(model), inputs.into())
            .into_result()
            .map(|v| v.into_vec())
    }
    /// The manifest (TOML text) of the host's model `model`: its inputs, cameras, action scale.
    pub fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        self.inner
            .model_manifest(RStr::from_str(model))
            .into_result()
            .map(|s| s.into_string())
    }
    /// Writes a message to the host's log, attributed to the running plugin.
    pub fn log(&self, message: &str) {
        self.inner.log(RStr::from_str(message));
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "non-string panic payload".to_string())
}

/// Runs `f`, turning a panic into a `SkillError` (abi_stable aborts on a panic that crosses
/// the boundary; we never let one reach it).
pub(crate) fn guard<T>(
    what: &str,
    f: impl FnOnce() -> Result<T, SkillError>,
) -> RResult<T, SkillError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => ROk(v),
        Ok(Err(e)) => RErr(e),
        Err(payload) => RErr(SkillError::new(
            ErrorKind::Panic,
            format!("panicked in {what}: {}", panic_message(&*payload)),
        )),
    }
}

/// Wraps a plugin's primitive for the ABI, catching panics.
#[doc(hidden)]
pub struct GuardedPrimitive<P>(pub P);

impl<P: Primitive> PrimitiveAbi for GuardedPrimitive<P> {
    fn start(&mut self, hw: HardwareMut<'_>) -> RResult<(), SkillError> {
        guard("start", || self.0.start(&mut Hardware::new(hw)))
    }
    fn tick(&mut self, hw: HardwareMut<'_>) -> RResult<TickStatusAbi_NE, SkillError> {
        guard("tick", || {
            Ok(TickStatusAbi_NE::new(
                match self.0.tick(&mut Hardware::new(hw))? {
                    Status::Running => TickStatusAbi::Running,
                    Status::Succeeded => TickStatusAbi::Succeeded,
                    Status::Failed(why) => TickStatusAbi::Failed(why.into()),
                },
            ))
        })
    }
    fn abort(&mut self, hw: HardwareMut<'_>) {
        let _ = guard("abort", || {
            self.0.abort(&mut Hardware::new(hw));
            Ok(())
        });
    }
}

/// Wraps a plugin's selector for the ABI, catching panics.
#[doc(hidden)]
pub struct GuardedSelector<S>(pub S);

impl<S: Selector> SelectorAbi for GuardedSelector<S> {
    fn reset(&mut self, task: &TaskInfo) -> RResult<(), SkillError> {
        guard("reset", || self.0.reset(task))
    }
    fn decide(
        &mut self,
        view: SelectorViewAbi<'_>,
        hw: HardwareMut<'_>,
    ) -> RResult<DecisionAbi_NE, SkillError> {
        guard("decide", || {
            let v = SelectorView {
                clip_index: view.clip_index as usize,
                clip_count: view.clip_count as usize,
                history: view.history.as_slice(),
                tcp_z: view.tcp_z,
            };
            Ok(DecisionAbi_NE::new(
                match self.0.decide(&v, &mut Hardware::new(hw))? {
                    Decision::Run(name) => DecisionAbi::Run(name.into()),
                    Decision::Act(t, g) => DecisionAbi::Act(t, g),
                    Decision::Finish => DecisionAbi::Finish,
                },
            ))
        })
    }
    fn observe_outcome(&mut self, primitive: RStr<'_>, succeeded: bool) {
        let _ = guard("observe_outcome", || {
            self.0.observe_outcome(primitive.as_str(), succeeded);
            Ok(())
        });
    }
}
