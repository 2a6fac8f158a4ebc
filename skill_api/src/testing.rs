//! Test helpers for plugin authors: a fake hardware to unit-test a primitive or selector
//! without a host, and the conformance checks every selector plugin passes.

use crate::host::{HostHardware, PrimitiveHandle, SelectorHandle};
use crate::plugin::{Decision, Ending, Level, Status};
use crate::types::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Pose, SkillError, TaskInfo,
    Tensor, Twist4,
};
use crate::{Primitive, Selector};

/// What a plugin asked of the fake hardware, in order.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// `send_twist`.
    Twist(Twist4),
    /// `move_to` or `start_move`.
    Move(Pose),
    /// `gripper`.
    Gripper(GripperCommand),
}

/// A model the fake host serves: its manifest (TOML text, as `Hardware::model_manifest` gives
/// it) and what it answers to the inputs a plugin passes (features are not bound).
#[derive(Clone)]
pub struct FakeModel {
    /// The name plugins ask for.
    pub name: String,
    /// The manifest's text.
    pub manifest: String,
    /// The outputs for the plugin's inputs.
    pub run: fn(&[Tensor]) -> Vec<Tensor>,
}

/// A hardware that records commands and answers from fixed state: the TCP jumps to each move
/// target and integrates twists over one control period; cameras give grey images.
pub struct FakeHardware {
    /// The TCP pose.
    pub pose: Pose,
    /// Whether the fingers hold something.
    pub holding: bool,
    /// The clip estimates.
    pub clips: Vec<ClipEstimate>,
    /// The current clip.
    pub current_clip: usize,
    /// Commands received.
    pub commands: Vec<Command>,
    /// Log lines received.
    pub logs: Vec<(Level, String)>,
    /// Features returned for every camera, if any.
    pub features: Option<Vec<f32>>,
    /// The clock (s); each twist advances it by one control period.
    pub time: f64,
    /// Models served through `infer`, `infer_head` and `model_manifest`.
    pub models: Vec<FakeModel>,
    seed: u64,
}

impl Default for FakeHardware {
    fn default() -> Self {
        Self {
            pose: Pose::from_xyz_yaw(0.0, 0.0, 0.1, 0.0),
            holding: false,
            clips: vec![ClipEstimate {
                position: [0.0, 0.0, 0.0],
                yaw: 0.0,
                marker: [220, 30, 30],
            }],
            current_clip: 0,
            commands: Vec::new(),
            logs: Vec::new(),
            features: None,
            time: 0.0,
            models: Vec::new(),
            seed: 0x9e3779b97f4a7c15,
        }
    }
}

impl FakeHardware {
    fn model(&self, name: &str) -> Result<&FakeModel, SkillError> {
        self.models
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| SkillError::unavailable(format!("the fake host has no model {name:?}")))
    }

    /// Runs a primitive built from `config` (TOML text) for at most `ticks` ticks, the way the
    /// scheduler does (start, ticks, stop); returns how it ended.
    pub fn run<P: Primitive>(&mut self, config: &str, ticks: u32) -> Result<Status, SkillError> {
        let cfg = crate::plugin::parse_config::<P::Config>(P::NAME, config)?;
        let mut h = PrimitiveHandle::in_process(P::new(cfg)?);
        h.start(self)?;
        let mut last = Status::Running;
        for _ in 0..ticks {
            last = h.tick(self)?;
            if last != Status::Running {
                break;
            }
        }
        let ending = match &last {
            Status::Succeeded => Ending::Succeeded,
            Status::Failed(r) => Ending::Failed(r.clone()),
            Status::Running => Ending::TickBudget,
        };
        h.stop(self, &ending);
        Ok(last)
    }
}

impl HostHardware for FakeHardware {
    fn tcp_pose(&self) -> Pose {
        self.pose
    }
    fn send_twist(&mut self, t: Twist4) -> Result<(), SkillError> {
        if ![t.vx, t.vy, t.vz, t.wz].iter().all(|v| v.is_finite()) {
            return Err(SkillError::hardware(format!("non-finite twist {t:?}")));
        }
        self.commands.push(Command::Twist(t));
        let dt = self.control_period();
        let (s, c) = self.pose.yaw().sin_cos();
        let [x, y, z] = self.pose.position;
        self.pose = Pose::from_xyz_yaw(
            x + (c * t.vx - s * t.vy) * dt,
            y + (s * t.vx + c * t.vy) * dt,
            z + t.vz * dt,
            self.pose.yaw() + t.wz * dt,
        );
        self.time += dt;
        Ok(())
    }
    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.start_move(pose)
    }
    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        if !pose.position.iter().all(|v| v.is_finite()) {
            return Err(SkillError::hardware(format!("non-finite target {pose:?}")));
        }
        self.commands.push(Command::Move(pose));
        self.pose = pose;
        Ok(())
    }
    fn move_done(&self) -> bool {
        true
    }
    fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.commands.push(Command::Gripper(command));
        Ok(())
    }
    fn holding(&self) -> bool {
        self.holding
    }
    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let cal = self.calibration(camera)?;
        let [w, h] = cal.size;
        Ok(Image {
            width: w,
            height: h,
            data: vec![128; (w * h * 3) as usize],
            camera: camera.into(),
            frame_id: 1,
            time: self.time,
        })
    }
    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        match camera {
            "wrist45" | "wrist225" | "top" | "side" => Ok(CameraCalibration {
                intrinsics: [128.0, 128.0, 64.0, 64.0],
                size: [128, 128],
                camera_to_base: Pose::from_xyz_yaw(0.0, 0.0, 1.0, 0.0),
            }),
            _ => Err(SkillError::unavailable(format!("no camera {camera:?}"))),
        }
    }
    fn current_clip(&self) -> usize {
        self.current_clip
    }
    fn clip(&self, index: usize) -> Option<ClipEstimate> {
        self.clips.get(index).copied()
    }
    fn clip_count(&self) -> usize {
        self.clips.len()
    }
    fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError> {
        self.clip(index)
            .ok_or_else(|| SkillError::unavailable(format!("no clip {index}")))
    }
    fn random_unit(&mut self) -> f64 {
        // splitmix64: reproducible without a dependency.
        self.seed = self.seed.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn features(&self, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        self.features.as_ref().map(|f| Features {
            camera: camera.into(),
            frame_id: frame_id.unwrap_or(1),
            time: self.time,
            data: f.clone(),
        })
    }
    fn infer(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        Ok((self.model(model)?.run)(&inputs))
    }
    fn infer_head(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        self.infer(model, inputs)
    }
    fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        Ok(self.model(model)?.manifest.clone())
    }
    fn log(&self, _level: Level, _message: &str) {}
    fn now(&self) -> f64 {
        self.time
    }
    fn control_period(&self) -> f64 {
        0.2
    }
}

/// The checks every selector passes, for selector `S` built from `config`: it resets, decides
/// on an empty history, after each known outcome and on every clip, and each decision names a
/// primitive (non-empty), acts with finite numbers, or finishes.
pub fn check_selector<S: Selector>(config: &str) -> Result<(), String> {
    check_selector_with::<S>(config, Vec::new())
}

/// [`check_selector`] on a fake host that serves `models` (for a selector that runs a head).
pub fn check_selector_with<S: Selector>(
    config: &str,
    models: Vec<FakeModel>,
) -> Result<(), String> {
    let cfg =
        crate::plugin::parse_config::<S::Config>(S::NAME, config).map_err(|e| e.to_string())?;
    let mut h = SelectorHandle::in_process(S::new(cfg).map_err(|e| e.to_string())?);
    let mut hw = FakeHardware {
        models,
        clips: (0..3)
            .map(|i| ClipEstimate {
                position: [0.1 * i as f64, 0.0, 0.0],
                yaw: 0.2,
                marker: [220, 30, 30],
            })
            .collect(),
        ..FakeHardware::default()
    };
    let task = TaskInfo {
        name: "conformance".into(),
        clips: hw.clips.clone(),
    };
    h.reset(&task).map_err(|e| format!("reset: {e}"))?;
    let endings = [
        Ending::Succeeded,
        Ending::Failed("no".into()),
        Ending::TickBudget,
        Ending::Refused("outside".into()),
    ];
    for clip in 0..3 {
        hw.current_clip = clip;
        let mut history: Vec<String> = Vec::new();
        for (k, ending) in endings.iter().cycle().take(8).enumerate() {
            let d = h
                .decide(clip, 3, &history, 0.1, &mut hw)
                .map_err(|e| format!("decide (clip {clip}, step {k}): {e}"))?;
            match d {
                Decision::Run(name) if name.is_empty() => {
                    return Err(format!("clip {clip}, step {k}: an empty primitive name"))
                }
                Decision::Run(name) => {
                    h.observe_outcome(&name, ending);
                    history.push(name);
                    if history.len() > 6 {
                        history.remove(0);
                    }
                }
                Decision::Act(t, _) if ![t.vx, t.vy, t.vz, t.wz].iter().all(|v| v.is_finite()) => {
                    return Err(format!("clip {clip}, step {k}: a non-finite action {t:?}"))
                }
                Decision::Act(..) => {}
                Decision::Finish => break,
            }
        }
    }
    h.reset(&task).map_err(|e| format!("a second reset: {e}"))?;
    Ok(())
}

/// Builds primitive `P` from a TOML table, as the host does (for unit tests of configuration).
pub fn build_primitive<P: Primitive>(config: &str) -> Result<P, SkillError> {
    P::new(crate::plugin::parse_config::<P::Config>(P::NAME, config)?)
}

/// Builds selector `S` from a TOML table, as the host does.
pub fn build_selector<S: Selector>(config: &str) -> Result<S, SkillError> {
    S::new(crate::plugin::parse_config::<S::Config>(S::NAME, config)?)
}
