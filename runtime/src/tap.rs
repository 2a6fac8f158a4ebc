//! A backend that records what the robot does at a fixed rate: every period of the backend's
//! clock (the 5 Hz of the paper's control), whatever is running, blocking moves included, it
//! captures the cameras, the TCP pose and the gripper. Wrapped around any backend; the frames
//! it takes are the same calls a plugin makes, so on a simulator recording changes nothing of
//! the episode (tested: equal digests with and without).

use std::sync::{Arc, Mutex};

use tether_skill_api::{CameraCalibration, GripperCommand, Image, Pose, SkillError};

use crate::backend::{Backend, Simulated};

/// What the tap saw at one moment.
#[derive(Clone, Debug)]
pub struct TapFrame {
    /// The backend's clock (s).
    pub time: f64,
    /// Index on the tap's grid (`time ~ index * period`); `None` for a frame taken on request.
    pub grid_index: Option<u64>,
    /// TCP pose (base frame).
    pub tcp: Pose,
    /// Whether the fingers hold something.
    pub holding: bool,
    /// The last gripper command sent (open until one is).
    pub gripper: GripperCommand,
    /// One image per tapped camera, in the tap's camera order.
    pub images: Vec<Image>,
}

/// The frames a [`Tap`] has taken, shared with whoever drains them.
#[derive(Clone, Default)]
pub struct TapLog(Arc<Mutex<TapState>>);

#[derive(Default)]
struct TapState {
    frames: Vec<TapFrame>,
    error: Option<String>,
}

impl TapLog {
    /// Takes the frames recorded so far (oldest first), leaving the log empty.
    pub fn drain(&self) -> Vec<TapFrame> {
        std::mem::take(&mut self.lock().frames)
    }

    /// Frames recorded so far.
    pub fn len(&self) -> usize {
        self.lock().frames.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first capture that failed, if any (the tap stops recording images after it).
    pub fn error(&self) -> Option<String> {
        self.lock().error.clone()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TapState> {
        // A panic while holding the lock leaves plain data behind: still readable.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A backend decorator that records a [`TapFrame`] at every multiple of `period` on the
/// backend's clock.
pub struct Tap {
    inner: Box<dyn Backend>,
    period: f64,
    cameras: Vec<String>,
    next: u64,
    gripper: GripperCommand,
    log: TapLog,
}

impl Tap {
    /// Wraps `inner`, recording `cameras` every `period` seconds from the next multiple of
    /// `period` on (a frame at the current time if it is one).
    pub fn new(inner: Box<dyn Backend>, period: f64, cameras: Vec<String>) -> (Self, TapLog) {
        let log = TapLog::default();
        let next = (inner.now() / period - 1e-9).ceil().max(0.0) as u64;
        (
            Self {
                inner,
                period,
                cameras,
                next,
                gripper: GripperCommand::Open,
                log: log.clone(),
            },
            log,
        )
    }

    /// The wrapped backend.
    pub fn inner(&self) -> &dyn Backend {
        &*self.inner
    }

    /// The wrapped backend, mutably.
    pub fn inner_mut(&mut self) -> &mut dyn Backend {
        &mut *self.inner
    }

    /// A frame now, off the grid (the moment a decision is taken), returned and not logged.
    pub fn snapshot(&mut self) -> Result<TapFrame, SkillError> {
        let mut images = Vec::with_capacity(self.cameras.len());
        for c in &self.cameras {
            images.push(self.inner.capture(c)?);
        }
        Ok(TapFrame {
            time: self.inner.now(),
            grid_index: None,
            tcp: self.inner.tcp_pose(),
            holding: self.inner.holding(),
            gripper: self.gripper,
            images,
        })
    }

    fn grid_time(&self) -> f64 {
        self.next as f64 * self.period
    }

    fn record(&mut self) {
        let failed = self.log.lock().error.is_some();
        let frame = if failed {
            None
        } else {
            match self.snapshot() {
                Ok(f) => Some(f),
                Err(e) => {
                    self.log.lock().error =
                        Some(format!("tap at t = {:.3} s: {e}", self.grid_time()));
                    None
                }
            }
        };
        if let Some(mut f) = frame {
            f.grid_index = Some(self.next);
            self.log.lock().frames.push(f);
        }
        self.next += 1;
    }
}

impl Backend for Tap {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn tcp_pose(&self) -> Pose {
        self.inner.tcp_pose()
    }
    fn tcp_speed(&self) -> f64 {
        self.inner.tcp_speed()
    }
    fn command_twist(&mut self, linear: [f64; 3], yaw_rate: f64) -> Result<(), SkillError> {
        self.inner.command_twist(linear, yaw_rate)
    }
    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.inner.start_move(pose)
    }
    fn command_gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        let r = self.inner.command_gripper(command);
        if r.is_ok() {
            self.gripper = command;
        }
        r
    }
    fn motion_done(&self) -> bool {
        self.inner.motion_done()
    }
    fn holding(&self) -> bool {
        self.inner.holding()
    }
    fn cameras(&self) -> Vec<String> {
        self.inner.cameras()
    }
    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        self.inner.capture(camera)
    }
    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        self.inner.calibration(camera)
    }
    fn stop(&mut self) {
        // Braking takes time on the backend's clock without passing through `wait_until`;
        // the grid resumes at the next multiple after it.
        self.inner.stop();
        let now = self.inner.now();
        while self.grid_time() < now - 1e-9 {
            self.next += 1;
        }
    }
    fn now(&self) -> f64 {
        self.inner.now()
    }
    fn wait_until(&mut self, t: f64) {
        while self.grid_time() <= t + 1e-9 {
            let g = self.grid_time();
            self.inner.wait_until(g);
            self.record();
        }
        self.inner.wait_until(t);
    }
    fn wait_motion(&mut self, timeout: f64) -> bool {
        let end = self.inner.now() + timeout;
        loop {
            if self.inner.motion_done() {
                return true;
            }
            let now = self.inner.now();
            if now >= end {
                return false;
            }
            let g = self.grid_time();
            if g <= now + 1e-9 {
                self.record();
                continue;
            }
            let done = self.inner.wait_motion(g.min(end) - now);
            if self.inner.now() >= g - 1e-9 {
                self.record();
            }
            if done {
                return true;
            }
        }
    }
    fn world_stamp(&self) -> u64 {
        self.inner.world_stamp()
    }
    fn max_deceleration(&self) -> f64 {
        self.inner.max_deceleration()
    }
    fn simulator(&self) -> Option<&dyn Simulated> {
        self.inner.simulator()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backends::null::NullBackend;

    fn tap(period: f64) -> (Tap, TapLog) {
        Tap::new(Box::new(NullBackend::default()), period, Vec::new())
    }

    #[test]
    fn records_every_period_of_waiting_and_of_moving() {
        let (mut t, log) = tap(0.2);
        t.wait_until(0.5);
        let times: Vec<u64> = log.drain().iter().filter_map(|f| f.grid_index).collect();
        assert_eq!(times, [0, 1, 2], "t = 0, 0.2, 0.4");
        t.start_move(Pose::from_xyz_yaw(0.3, 0.0, 0.2, 0.0))
            .expect("move");
        assert!(t.wait_motion(10.0), "the move ends");
        let frames = log.drain();
        assert!(!frames.is_empty(), "frames inside a blocking move");
        for w in frames.windows(2) {
            assert_eq!(w[1].grid_index, w[0].grid_index.map(|i| i + 1), "no gaps");
        }
        for f in &frames {
            let i = f.grid_index.expect("on the grid");
            assert!((f.time - i as f64 * 0.2).abs() < 0.011, "{} at {i}", f.time);
        }
        assert_eq!(frames[0].grid_index, Some(3));
    }

    #[test]
    fn a_snapshot_is_off_the_grid_and_not_logged() {
        let (mut t, log) = tap(0.2);
        t.command_gripper(GripperCommand::Close).expect("close");
        let f = t.snapshot().expect("snapshot");
        assert_eq!(f.grid_index, None);
        assert_eq!(f.gripper, GripperCommand::Close);
        assert!(log.is_empty());
    }
}
