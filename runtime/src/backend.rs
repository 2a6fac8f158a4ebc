//! Hardware backends: what a robot offers, and nothing more. Everything else a plugin relies
//! on (safety, the seeded generator, the blackboard, models, the current stage) is the host
//! context's (`context.rs`), the same for every backend.
//!
//! A backend moves the arm only when told to and keeps no clock of its own beyond `now`:
//! the scheduler owns the control tick and calls `wait_until` between ticks.

use std::any::Any;

use tether_skill_api::{CameraCalibration, ClipEstimate, GripperCommand, Image, Pose, SkillError};

/// Access to a backend's concrete type (implemented for every type; see
/// `HostContext::backend_as`).
pub trait AsAny: Any {
    /// As `Any`.
    fn as_any(&self) -> &dyn Any;
    /// As `Any`, mutably.
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<T: Any> AsAny for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

/// The hardware calls of a robot (or a simulator standing in for one).
///
/// Commands arrive already checked by the host's safety layer (frame mapping, NaN, speed
/// clamp, workspace box); a backend may refuse them again, never loosen them.
pub trait Backend: AsAny {
    /// A short name for logs and records (`sim`, `null`, `franka`).
    fn name(&self) -> &str;
    /// The TCP pose now (base frame).
    fn tcp_pose(&self) -> Pose;
    /// The TCP's linear speed now (m/s).
    fn tcp_speed(&self) -> f64;
    /// Commands a base-frame TCP velocity (m/s) and yaw rate (rad/s), held until the next
    /// command, a stop, or the backend's own command timeout. Returns at once.
    fn command_twist(&mut self, linear: [f64; 3], yaw_rate: f64) -> Result<(), SkillError>;
    /// Starts a profiled move of the TCP to `pose`; returns at once. `motion_done` says when
    /// it has arrived; a new command or `stop` interrupts it.
    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError>;
    /// Starts opening or closing the fingers; returns at once.
    fn command_gripper(&mut self, command: GripperCommand) -> Result<(), SkillError>;
    /// Whether the arm and the fingers are at rest (a move or a gripper command finished).
    fn motion_done(&self) -> bool;
    /// Whether the fingers hold something.
    fn holding(&self) -> bool;
    /// The fault that stopped the arm for the rest of the episode, if one did (a robot server
    /// that failed or stalled, a camera that stopped): the scheduler ends the episode with it.
    fn fault(&self) -> Option<String> {
        None
    }
    /// The cameras this backend has, by name.
    fn cameras(&self) -> Vec<String>;
    /// A fresh RGB8 image from `camera` (the host numbers the frames).
    fn capture(&mut self, camera: &str) -> Result<Image, SkillError>;
    /// The calibration of `camera`.
    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError>;
    /// Stops the arm at once (zero twist, any move cancelled) and returns when it is at rest
    /// or the backend's braking time is over.
    fn stop(&mut self);
    /// Seconds since the backend was opened: simulated time in a simulator, wall time on a
    /// robot.
    fn now(&self) -> f64;
    /// Returns when `now() >= t` (at once if it already is): a simulator steps, a robot sleeps.
    fn wait_until(&mut self, t: f64);
    /// Waits until `motion_done` or `timeout` seconds have passed; whether the motion ended.
    fn wait_motion(&mut self, timeout: f64) -> bool {
        let end = self.now() + timeout;
        while !self.motion_done() {
            if self.now() >= end {
                return false;
            }
            let t = (self.now() + 0.01).min(end);
            self.wait_until(t);
        }
        true
    }
    /// A value that changes whenever the world may have moved (the host encodes the cameras
    /// again only when it changed). A robot's world always moves: its default is the clock.
    fn world_stamp(&self) -> u64 {
        (self.now() * 1e6) as u64
    }
    /// How hard the arm brakes (m/s^2): the safety layer keeps the TCP able to stop inside the
    /// workspace box. A backend that does not know says less than it can do.
    fn max_deceleration(&self) -> f64 {
        1.0
    }
    /// The simulator-only extras (truth, verdict, digest), where this backend is a simulator.
    fn simulator(&self) -> Option<&dyn Simulated> {
        None
    }
}

/// What only a simulator can offer: privileged truth, a verdict without an operator, and a
/// fingerprint of the full state for replay checks. Kept apart from [`Backend`] so that no
/// host code can depend on it by accident.
pub trait Simulated {
    /// The exact pose of stage target `index` (a clip), where it exists.
    fn true_clip(&self, index: usize) -> Option<ClipEstimate>;
    /// Per stage, whether it is achieved now (per clip, whether the cord is routed through it).
    fn judge(&self) -> Vec<bool>;
    /// A fingerprint of the full state: equal only for bit-identical states.
    fn digest(&self) -> String;
}
